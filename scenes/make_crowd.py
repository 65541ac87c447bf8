"""Write scenes/crowd.xml: scenes/crowd.py's crowd of 101 Dachshunds as an XML scene.

    .venv/bin/python scenes/make_crowd.py

The XML is the dict scene written element by element (fakefur_mi.xmlscene), its mesh
named relative to scenes/; tests/test_crowd.py checks that the two load the same.
"""

import importlib.util
import os

HERE = os.path.dirname(os.path.abspath(__file__))
HEAD = '''<?xml version="1.0" encoding="utf-8"?>
<!--  A crowd of 101 Dachshunds on a field, each with a coat of its own, under one
      fakefur coat whose colour, skin, density and hair direction are fakefur_herd
      textures (fakefur_mi/plugins/fakefur_herd.py). Written by scenes/make_crowd.py from crowd.py,
      which takes -D count=1..101 (this file is the 101; its textures' "count" and the
      instances go together). -->
'''


def main():
    import mitsuba as mi
    mi.set_variant('scalar_rgb')
    from fakefur_mi import xmlscene
    spec = importlib.util.spec_from_file_location('crowd', os.path.join(HERE, 'crowd.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    root = xmlscene.dict_to_tree(module.make_scene())
    for group in root.iter('shape'):  # the shapegroup's mesh under its key, as load_dict
        if group.get('type') == 'shapegroup':
            for el in group.findall('shape'):
                el.set('id', el.attrib.pop('name'))
    for el in root.iter('string'):  # the mesh, named from scenes/
        if el.get('name') == 'filename':
            el.set('value', os.path.relpath(el.get('value'), HERE))
    with open(os.path.join(HERE, 'crowd.xml'), 'w', encoding='utf-8') as f:
        f.write(xmlscene.to_text(root, HEAD))
    print('wrote scenes/crowd.xml')


if __name__ == '__main__':
    main()

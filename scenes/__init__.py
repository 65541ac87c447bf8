"""The case study's scenes, shipped with fakefur_mi as the package ``fakefur_mi.scenes``.

The repository's ``scenes/`` folder is this package (``pyproject.toml`` maps it):
XML scenes, their Python dict-scene twins (``dachshund.make_scene``), the
Dachshund mesh and its generator. Find a file with
:func:`fakefur_mi.scene.shipped_scene`.
"""

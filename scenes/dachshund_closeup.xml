<?xml version="1.0" encoding="utf-8"?>
<!--  Close-up of the head and shoulder against the sky, where the coat turns edge-on
         (alpha -> 1): Figure 4 colours, a full coat (density 20), and the fur layer past
         the skin: a soft rim of hair beyond the outline (fakefur_mi.load_file and the
         fakefur command grow it and render with volpath; mi.load_file renders the coat
         alone).
      Table 1 of the case study: hair area 0.15, 100 hairs, Kd 0.5, Ks 0.5, Kd_skin 1.0;
      the hair direction comes from the mesh (vertex_hair, world space).
      Colours are the sRGB 8-bit values decoded to linear (colour-science).
      Lights (docs/case-study.md, "Lights"): ambient 0.3 -> constant radiance 0.3; diffuse 0.3 -> a
      directional irradiance of 0.3 pi. Same scene as dachshund.make_scene('closeup'). -->
<scene version="3.0.0">
    <default name="density" value="20"/>

    <integrator type="path">
        <integer name="max_depth" value="6"/>
    </integrator>

    <sensor type="perspective" id="sensor">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="22, 6, -15" target="9, 2.5, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="256"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="640"/>
            <integer name="height" value="400"/>
            <rfilter type="gaussian"/>
        </film>
    </sensor>

    <shape type="ply" id="dog">
        <string name="filename" value="meshes/dachshund.ply"/>
        <bsdf type="fakefur">
            <rgb name="hair_color" value="0.637597, 0.287441, 0.177888"/>
            <rgb name="skin_color" value="1, 0.467784, 0.533276"/>
            <float name="kd" value="0.5"/>
            <float name="ks" value="0.5"/>
            <float name="kd_skin" value="1.0"/>
            <float name="density" value="$density"/>
            <!-- Table 1's hair area 0.15 as hairs 0.3 long tapering 2:1, for the fur
                 layer past the skin (shell) over curved skin -->
            <float name="length" value="0.3"/>
            <float name="radius_base" value="0.333333333"/>
            <float name="radius_tip" value="0.166666667"/>
            <integer name="hair_count" value="100"/>
            <boolean name="shell" value="true"/>
            <boolean name="curved" value="true"/>
            <texture type="mesh_attribute" name="tangent">
                <string name="name" value="vertex_hair"/>
            </texture>
            <string name="tangent_space" value="world"/>
        </bsdf>
    </shape>

    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <scale value="500"/>
            <rotate x="1" angle="-90"/>
            <translate y="-4.73"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.45"/>
        </bsdf>
    </shape>

    <emitter type="directional" id="key">
        <vector name="direction" value="1, -1, 1"/>
        <rgb name="irradiance" value="0.942478"/>
    </emitter>

    <emitter type="constant" id="ambient">
        <rgb name="radiance" value="0.3"/>
    </emitter>
</scene>

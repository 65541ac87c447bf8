<?xml version="1.0" encoding="utf-8"?>
<!--  The close-up (dachshund_closeup.xml) with a thin-haired coat as the hybrid: the
         package's loaders (fakefur_mi.load_file, the fakefur command and view) grow
         explicit strands where this camera resolves single hairs and along the outline,
         and leave the coat the rest of the density; -D hybrid=false renders the same
         coat as fake fur alone. mi.load_file renders the coat alone, and says so.
      The coat: hairs 0.3 long, radius 4e-4 at the root and 2e-4 at the tip, 6000 per
         unit area (D A_h = 1.08), Figure 4 colours, Kd 0.5, Ks 0.5, Kd_skin 1.0; the
         hair direction comes from the mesh (vertex_hair, world space).
      Lights (docs/case-study.md, "Lights"): ambient 0.3 -> constant radiance 0.3; diffuse 0.3 -> a
      directional irradiance of 0.3 pi. Same scene as dachshund.make_scene('hybrid'). -->
<scene version="3.0.0">
    <default name="density" value="6000"/>
    <default name="hybrid" value="true"/>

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
            <float name="length" value="0.3"/>
            <float name="radius_base" value="4e-4"/>
            <float name="radius_tip" value="2e-4"/>
            <integer name="hair_count" value="100"/>
            <!-- strands where the camera needs them, over curved skin -->
            <boolean name="hybrid" value="$hybrid"/>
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

<?xml version="1.0" encoding="utf-8"?>
<!-- A third-party mesh of the common kind (tests/data/cow.obj: 5,804 triangles, positions
     and faces only, no UVs), combed without preprocessing (tangent_space "comb"), under
     the case study's lights: the live view's benchmark on a mesh the project did not
     make. -->
<scene version="3.0.0">
    <default name="density" value="20"/>

    <integrator type="path">
        <integer name="max_depth" value="6"/>
    </integrator>

    <sensor type="perspective" id="sensor">
        <float name="fov" value="35"/>
        <transform name="to_world">
            <lookat origin="3.2, 0.6, 0.9" target="0, -0.05, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="64"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="320"/>
            <integer name="height" value="240"/>
        </film>
    </sensor>

    <shape type="obj" id="cow">
        <string name="filename" value="../../tests/data/cow.obj"/>
        <bsdf type="fakefur">
            <rgb name="hair_color" value="0.35, 0.22, 0.12"/>
            <rgb name="skin_color" value="0.9, 0.6, 0.55"/>
            <float name="density" value="$density"/>
            <float name="hair_area" value="0.15"/>
            <string name="tangent_space" value="comb"/>
            <vector name="tangent" value="0, 0, -1"/>
            <float name="lift" value="20"/>
        </bsdf>
    </shape>

    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <scale value="50"/>
            <rotate x="1" angle="-90"/>
            <translate y="-0.62"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.45"/>
        </bsdf>
    </shape>

    <emitter type="directional" id="key">
        <vector name="direction" value="-1, -1, -0.5"/>
        <rgb name="irradiance" value="0.942478"/>
    </emitter>

    <emitter type="constant" id="ambient">
        <rgb name="radiance" value="0.3"/>
    </emitter>
</scene>

<?xml version="1.0" encoding="utf-8"?>
<!--  A furred sphere for fitting fakefur parameters (fakefur fit, tests/test_fit.py): a
      glossy coat whose highlight shows the exponent, a key light from the viewer's
      upper right and a dim ambient light. Seen from -y with +z up, so that the
      sphere's poles (where its frame degenerates) are at the top and bottom. -->
<scene version="3.0.0">
    <default name="hair_color" value="0.6, 0.3, 0.15"/>
    <default name="skin_color" value="0.9, 0.55, 0.5"/>
    <default name="density" value="4"/>
    <default name="exponent" value="40"/>
    <default name="kd" value="0.4"/>
    <default name="ks" value="0.6"/>
    <default name="shadow" value="0.5"/>
    <default name="res" value="96"/>

    <integrator type="path">
        <integer name="max_depth" value="3"/>
    </integrator>

    <sensor type="perspective" id="sensor">
        <float name="fov" value="30"/>
        <transform name="to_world">
            <lookat origin="0, -4.5, 0" target="0, 0, 0" up="0, 0, 1"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="64"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
        </film>
    </sensor>

    <shape type="sphere" id="ball">
        <bsdf type="fakefur">
            <rgb name="hair_color" value="$hair_color"/>
            <rgb name="skin_color" value="$skin_color"/>
            <float name="density" value="$density"/>
            <float name="exponent" value="$exponent"/>
            <float name="kd" value="$kd"/>
            <float name="ks" value="$ks"/>
            <float name="shadow" value="$shadow"/>
            <vector name="tangent" value="1, 0.3, 1"/>
        </bsdf>
    </shape>

    <emitter type="directional" id="key">
        <vector name="direction" value="-1, 1, -0.8"/>
        <rgb name="irradiance" value="3"/>
    </emitter>

    <emitter type="constant" id="ambient">
        <rgb name="radiance" value="0.1"/>
    </emitter>
</scene>

<!-- A BTF-covered sphere.  Parameters (mi.load_file(path, name=value) or `mlvq render --light`):
     btf (required: .mlvq or resampled .btfc), light = envmap | point, spp, width, height, max_depth, filter_type = bilinear | nearest,
     stochastic = texels+view | texels | none (the plugin's, default texels+view).
     The sphere's uv is (phi / 2pi, theta / pi); to_uv tiles the material 8 x 4 times so texels stay square. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="width" value="256"/>
    <default name="height" value="256"/>
    <default name="max_depth" value="3"/>
    <default name="light" value="envmap"/>
    <default name="filter_type" value="bilinear"/>
    <default name="stochastic" value="texels+view"/>
    <default name="env_rotate" value="0"/>
    <default name="env_scale" value="0.7"/>
    <default name="point_intensity" value="60"/>
    <default name="tile_u" value="8"/>
    <default name="tile_v" value="4"/>

    <integrator type="path">
        <integer name="max_depth" value="$max_depth"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="28"/>
        <transform name="to_world">
            <lookat origin="0, 1.2, 4.6" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$width"/>
            <integer name="height" value="$height"/>
            <rfilter type="gaussian"/>
        </film>
    </sensor>

    <bsdf type="btf" id="material">
        <string name="filename" value="$btf"/>
        <string name="filter_type" value="$filter_type"/>
        <string name="stochastic" value="$stochastic"/>
        <transform name="to_uv">
            <scale x="$tile_u" y="$tile_v"/>
        </transform>
    </bsdf>

    <shape type="sphere">
        <!-- Poles up and down (y), so the uv seam and poles face away from the camera. -->
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
        </transform>
        <ref id="material"/>
    </shape>

    <include filename="lights/$light.xml"/>
</scene>

<!-- The Stanford bunny (npm bunny@1.0.1, UVs by tools/make_scenes.py) covered with a BTF.
     Parameters as in sphere.xml: btf (required), light = envmap | point, spp, width, height, max_depth,
     filter_type = bilinear | nearest, stochastic = texels+view | texels | none, tile. -->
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
    <default name="tile" value="6"/>

    <integrator type="path">
        <integer name="max_depth" value="$max_depth"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world">
            <lookat origin="0.9, 0.9, 2.4" target="0, 0.45, 0" up="0, 1, 0"/>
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
        <float name="tile" value="$tile"/>
    </bsdf>

    <shape type="ply">
        <string name="filename" value="bunny.ply"/>
        <ref id="material"/>
    </shape>

    <include filename="lights/$light.xml"/>
</scene>

<!-- HDR environment map (apartment, from npm @pmndrs/assets 1.7.0; see tools/make_scenes.py). -->
<scene version="3.0.0">
    <emitter type="envmap">
        <string name="filename" value="envmap.exr"/>
        <float name="scale" value="$env_scale"/>
        <transform name="to_world">
            <rotate y="1" angle="$env_rotate"/>
        </transform>
    </emitter>
</scene>

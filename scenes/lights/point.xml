<!-- A single point light above, to the right of and in front of the object (shadows and highlights). -->
<scene version="3.0.0">
    <emitter type="point">
        <point name="position" x="3" y="4" z="4"/>
        <rgb name="intensity" value="$point_intensity"/>
    </emitter>
</scene>

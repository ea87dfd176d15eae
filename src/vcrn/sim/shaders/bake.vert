// One quad per baked tile (instanced): the tile's slot rectangle in the albedo atlas.
in vec2 a_tile_origin;  // world xy of the tile's first content texel's lower corner
in vec2 a_slot_origin;  // atlas texel of the slot's corner (its border texel)
flat out vec2 v_tile_origin;
flat out vec2 v_slot_origin;

void main() {
    vec2 corner = vec2(float(gl_VertexID & 1), float((gl_VertexID >> 1) & 1));
    vec2 texel = a_slot_origin + corner * float(SLOT_TEXELS);
    gl_Position = vec4(texel / float(SLOT_TEXELS * SLOTS_PER_SIDE) * 2.0 - 1.0, 0.0, 1.0);
    v_tile_origin = a_tile_origin;
    v_slot_origin = a_slot_origin;
}

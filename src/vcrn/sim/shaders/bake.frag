// The seabed albedo at one atlas texel's world position (texel 1 of a slot is the tile's first
// content texel; texels 0 and SLOT_TEXELS - 1 are the neighbours' border for bilinear sampling).
flat in vec2 v_tile_origin;
flat in vec2 v_slot_origin;
out vec4 f_albedo;

void main() {
    vec2 p = v_tile_origin + (gl_FragCoord.xy - v_slot_origin - 1.0) * ALBEDO_PITCH;
    f_albedo = vec4(seabed_albedo(p), 1.0);
}

// Seafloor albedo at a world position: the GLSL twin of vcrn/sim/texture.py (keep them in step).
// Constants come from SeabedTexture.glsl_defines(); the samplers are bound by render_gl.py.

uniform sampler2DArray u_textures;  // R32F real textures, LINEAR, REPEAT
uniform sampler2D u_cells_1;  // per cell (scale cos, scale sin, u offset + 2 layer, v offset)
uniform sampler2D u_cells_2;
uniform sampler2D u_noise;    // lattices, float32, LINEAR, CLAMP: (big, patches, hue, -)
uniform sampler2D u_grain;

vec4 lattice(sampler2D table, vec2 p, float step, vec2 origin) {
    vec2 g = p / step - origin;
    vec2 i = floor(g);
    vec2 f = g - i;
    vec2 s = f * f * (3.0 - 2.0 * f);
    return textureLod(table, (i + s + 0.5) / vec2(textureSize(table, 0)), 0.0);
}

float cell_layer(vec2 p, float cell, ivec2 origin, sampler2D table) {
    vec2 g = p / cell - 0.5;
    vec2 i0 = floor(g);
    vec2 s = smoothstep(vec2(BLEND_EDGE_0), vec2(BLEND_EDGE_1), g - i0);
    ivec2 last = textureSize(table, 0) - 1;
    float acc = 0.0;
    float wsum2 = 0.0;
    for (int k = 0; k < 4; ++k) {
        vec2 o = vec2(float(k & 1), float(k >> 1));
        vec2 c = i0 + o;
        vec2 wo = mix(1.0 - s, s, o);
        float w = wo.x * wo.y;
        if (w <= 0.0) continue;
        ivec2 t = clamp(ivec2(c) - origin, ivec2(0), last);
        vec4 a = texelFetch(table, t, 0);
        vec2 d = p - (c + 0.5) * cell;
        vec2 uv = vec2(a.x * d.x - a.y * d.y, a.y * d.x + a.x * d.y) + a.zw;
        acc += w * (textureLod(u_textures, vec3(uv, floor(a.z * 0.5)), 0.0).r - 0.5);
        wsum2 += w * w;
    }
    return acc / sqrt(wsum2);
}

vec3 seabed_albedo(vec2 p) {
    float d1 = cell_layer(p, CELL_1, CELLS_1_ORIGIN, u_cells_1);
    vec2 q = vec2(GRID_2_COS * p.x - GRID_2_SIN * p.y, GRID_2_SIN * p.x + GRID_2_COS * p.y)
        + GRID_2_SHIFT;
    float d2 = cell_layer(q, CELL_2, CELLS_2_ORIGIN, u_cells_2);
    float detail = 0.6 * d1 + 0.45 * d2;
    vec4 noise = lattice(u_noise, p, NOISE_STEP, NOISE_ORIGIN);
    float big = 0.6 * noise.x + 0.4 * noise.y;
    float grain = lattice(u_grain, p, GRAIN_STEP, GRAIN_ORIGIN).r - 0.5;
    float hue = noise.z;
    float grey = (0.42 + 0.3 * (big - 0.5)) * (1.0 + 2.2 * detail + 0.35 * grain);
    return clamp(grey * mix(SAND_A, SAND_B, hue), 0.0, 1.0);
}

#ifdef BAKED
// The same albedo read back from the atlas that albedo_atlas.py bakes: the atlas wraps around the
// world, so tile (i, j) sits in slot (i mod n, j mod n); one bilinear fetch inside the slot, whose
// border texels make the seams exact.
uniform sampler2D u_atlas;  // RGBA8, LINEAR

vec3 surface_albedo(vec2 p) {
    vec2 g = p / ALBEDO_TILE;
    vec2 tile = floor(g);
    vec2 slot = mod(tile, float(SLOTS_PER_SIDE));
    vec2 texel = slot * float(SLOT_TEXELS) + 1.0 + (g - tile) * float(SLOT_TEXELS - 2);
    return textureLod(u_atlas, texel / float(SLOT_TEXELS * SLOTS_PER_SIDE), 0.0).rgb;
}
#else
vec3 surface_albedo(vec2 p) {
    return seabed_albedo(p);
}
#endif

// texture.py's SeabedTexture.silted: blocks of a concrete mattress with dark joints
vec3 silted_albedo(vec2 p) {
    vec2 g = p / BLOCK_SIZE;
    vec2 f = abs(g - floor(g) - 0.5);
    float to_joint = BLOCK_SIZE * (0.5 - max(f.x, f.y));
    float half_joint = JOINT_WIDTH / 2.0;
    float joint = 1.0 - smoothstep(half_joint - JOINT_SOFTNESS, half_joint + JOINT_SOFTNESS, to_joint);
    vec2 centre = (floor(g) + 0.5) * BLOCK_SIZE;
    float shade = 1.0 + BLOCK_SHADE * (lattice(u_grain, centre, GRAIN_STEP, GRAIN_ORIGIN).r - 0.5);
    vec3 silt = SILT_GREY + SILT_CONTRAST * (surface_albedo(p) - SILT_GREY);
    return silt * (shade * (1.0 - JOINT_DARKENING * joint));
}

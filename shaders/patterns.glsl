// sdf_fracture GLSL pattern library.  A cell value is vec2(cell id, distance to
// the cell's wall).  Cell kinds read their data from the global array
// sf_table, which the generated shader defines before this library (offsets
// are absolute indices into it).  Mirrors sdf_fracture/patterns/cells.py.

vec2 cBoxCells(vec3 p, float off) {
    int base = int(off);
    int n = int(sf_table[base]);
    float best = 1e30;
    float bestId = 0.0;
    for (int i = 0; i < n; i++) {
        int r = base + 1 + 6 * i;
        float d = fIntervalBox(p, vec3(sf_table[r], sf_table[r + 1], sf_table[r + 2]),
                               vec3(sf_table[r + 3], sf_table[r + 4], sf_table[r + 5]));
        if (d < best) { best = d; bestId = float(i); }
    }
    return vec2(bestId, -best);
}

vec2 cSectorCells(vec3 p, float off) {
    int base = int(off);
    int n = int(sf_table[base]);
    float best = 1e30;
    float bestId = 0.0;
    for (int i = 0; i < n; i++) {
        int r = base + 1 + 4 * i;
        float d = fSector(p, sf_table[r], sf_table[r + 1], sf_table[r + 2], sf_table[r + 3]);
        if (d < best) { best = d; bestId = float(i); }
    }
    return vec2(bestId, -best);
}

// Nearest seed by a greedy walk over the Delaunay graph, then the nearest
// bisector plane among its neighbours (see sdf_fracture/patterns/cells.py).
vec2 cVoronoi(vec3 p, float off) {
    int base = int(off);
    int n = int(sf_table[base]);
    ivec3 dims = ivec3(int(sf_table[base + 1]), int(sf_table[base + 2]), int(sf_table[base + 3]));
    vec3 lo = vec3(sf_table[base + 4], sf_table[base + 5], sf_table[base + 6]);
    float h = sf_table[base + 7];
    vec3 x = p - vec3(sf_table[base + 8], sf_table[base + 9], sf_table[base + 10]);
    int rep0 = base + 11;
    int s0 = rep0 + dims.x * dims.y * dims.z;
    int nb0 = s0 + 3 * n;
    ivec3 c = ivec3(clamp(floor((x - lo) / h), vec3(0.0), vec3(dims - 1)));
    int bi = int(sf_table[rep0 + (c.x * dims.y + c.y) * dims.z + c.z]);
    vec3 d = x - vec3(sf_table[s0 + 3 * bi], sf_table[s0 + 3 * bi + 1], sf_table[s0 + 3 * bi + 2]);
    float best = dot(d, d);
    bool moving = true;
    for (int step = 0; step < 100000 && moving; step++) {
        moving = false;
        int nxt = bi;
        int t1 = int(sf_table[nb0 + bi + 1]);
        for (int t = int(sf_table[nb0 + bi]); t < t1; t++) {
            int j = int(sf_table[nb0 + n + 1 + t]);
            vec3 dj = x - vec3(sf_table[s0 + 3 * j], sf_table[s0 + 3 * j + 1], sf_table[s0 + 3 * j + 2]);
            float d2 = dot(dj, dj);
            if (d2 < best) { best = d2; nxt = j; moving = true; }
        }
        bi = nxt;
    }
    vec3 s1 = vec3(sf_table[s0 + 3 * bi], sf_table[s0 + 3 * bi + 1], sf_table[s0 + 3 * bi + 2]);
    vec3 u = x - s1;
    float wall = 1e30;
    int t1 = int(sf_table[nb0 + bi + 1]);
    for (int t = int(sf_table[nb0 + bi]); t < t1; t++) {
        int j = int(sf_table[nb0 + n + 1 + t]);
        vec3 e = vec3(sf_table[s0 + 3 * j], sf_table[s0 + 3 * j + 1], sf_table[s0 + 3 * j + 2]) - s1;
        float le = length(e);
        if (le > 0.0) wall = min(wall, 0.5 * le - dot(u, e) / le);
    }
    return vec2(float(bi), wall);
}

vec2 cScale(vec2 c, float s) { return vec2(c.x, c.y >= 0.5e30 ? c.y : c.y * s); }

vec2 cWithin(vec2 c, float d, float invLip, float nInner) {
    float wall = abs(d) * invLip;
    return d < 0.0 ? vec2(c.x, min(c.y, wall)) : vec2(nInner, wall);
}

vec2 cRefine(vec2 c, vec2 sub, float off, float nParent, float nSub) {
    float k = sf_table[int(off) + int(c.x)];
    if (k < 0.0) return c;
    float id = sub.x == 0.0 ? c.x : nParent + k * (nSub - 1.0) + sub.x - 1.0;
    return vec2(id, min(c.y, sub.y));
}

vec2 cLabelBoxes(vec3 p, float off) {
    int base = int(off);
    int n = int(sf_table[base]);
    float best = 1e30;
    float own = 0.0;
    for (int i = 0; i < n; i++) {
        int r = base + 1 + 7 * i;
        float d = fIntervalBox(p, vec3(sf_table[r], sf_table[r + 1], sf_table[r + 2]),
                               vec3(sf_table[r + 3], sf_table[r + 4], sf_table[r + 5]));
        if (d < best) { best = d; own = sf_table[r + 6]; }
    }
    float wall = 1e30;
    for (int i = 0; i < n; i++) {
        int r = base + 1 + 7 * i;
        if (sf_table[r + 6] == own) continue;
        wall = min(wall, fIntervalBox(p, vec3(sf_table[r], sf_table[r + 1], sf_table[r + 2]),
                                      vec3(sf_table[r + 3], sf_table[r + 4], sf_table[r + 5])));
    }
    return vec2(own, wall);
}

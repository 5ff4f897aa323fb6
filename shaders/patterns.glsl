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

float _cBoxGap2(vec3 x, vec3 lo, float h, ivec3 k) {
    vec3 clo = lo + h * vec3(k);
    vec3 gap = max(max(clo - x, x - (clo + h)), 0.0);
    return dot(gap, gap);
}

vec2 cVoronoi(vec3 p, float off) {
    int base = int(off);
    int n = int(sf_table[base]);
    ivec3 dims = ivec3(int(sf_table[base + 1]), int(sf_table[base + 2]), int(sf_table[base + 3]));
    vec3 lo = vec3(sf_table[base + 4], sf_table[base + 5], sf_table[base + 6]);
    float h = sf_table[base + 7];
    vec3 x = p - vec3(sf_table[base + 8], sf_table[base + 9], sf_table[base + 10]);
    int start = base + 11;
    int s0 = start + dims.x * dims.y * dims.z + 1;
    int id0 = s0 + 3 * n;
    ivec3 c = ivec3(clamp(floor((x - lo) / h), vec3(0.0), vec3(dims - 1)));
    int maxR = max(dims.x, max(dims.y, dims.z));
    float best = 1e30;
    int bi = -1;
    for (int r = 0; r <= maxR; r++) {
        if (bi >= 0 && float(r - 1) * h > 0.0 && pow(float(r - 1) * h, 2.0) >= best) break;
        for (int dx = -r; dx <= r; dx++) for (int dy = -r; dy <= r; dy++) {
            bool edge = abs(dx) == r || abs(dy) == r;
            for (int dz = -r; dz <= r; dz += (edge || r == 0) ? 1 : 2 * r) {
                ivec3 k = c + ivec3(dx, dy, dz);
                if (any(lessThan(k, ivec3(0))) || any(greaterThanEqual(k, dims))) continue;
                if (_cBoxGap2(x, lo, h, k) >= best) continue;
                int g = (k.x * dims.y + k.y) * dims.z + k.z;
                int j1 = int(sf_table[start + g + 1]);
                for (int j = int(sf_table[start + g]); j < j1; j++) {
                    vec3 s = vec3(sf_table[s0 + 3 * j], sf_table[s0 + 3 * j + 1], sf_table[s0 + 3 * j + 2]);
                    vec3 dd = x - s;
                    float d2 = dot(dd, dd);
                    if (d2 < best) { best = d2; bi = j; }
                }
            }
        }
    }
    vec3 s1 = vec3(sf_table[s0 + 3 * bi], sf_table[s0 + 3 * bi + 1], sf_table[s0 + 3 * bi + 2]);
    float d1 = sqrt(best);
    vec3 u = x - s1;
    float wall = 1e30;
    for (int r = 0; r <= maxR; r++) {
        if (float(r - 1) * h > 0.0 && float(r - 1) * h >= d1 + 2.0 * wall) break;
        for (int dx = -r; dx <= r; dx++) for (int dy = -r; dy <= r; dy++) {
            bool edge = abs(dx) == r || abs(dy) == r;
            for (int dz = -r; dz <= r; dz += (edge || r == 0) ? 1 : 2 * r) {
                ivec3 k = c + ivec3(dx, dy, dz);
                if (any(lessThan(k, ivec3(0))) || any(greaterThanEqual(k, dims))) continue;
                float reach = d1 + 2.0 * wall;
                if (_cBoxGap2(x, lo, h, k) >= reach * reach) continue;
                int g = (k.x * dims.y + k.y) * dims.z + k.z;
                int j1 = int(sf_table[start + g + 1]);
                for (int j = int(sf_table[start + g]); j < j1; j++) {
                    if (j == bi) continue;
                    vec3 e = vec3(sf_table[s0 + 3 * j], sf_table[s0 + 3 * j + 1], sf_table[s0 + 3 * j + 2]) - s1;
                    float le = length(e);
                    wall = min(wall, 0.5 * le - dot(u, e) / le);
                }
            }
        }
    }
    return vec2(sf_table[id0 + bi], wall);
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

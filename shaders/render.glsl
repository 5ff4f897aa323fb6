// sdf_fracture renderer: the GLSL twin of sdf_fracture/rendering/kernels.py.
//
// The generator (sdf_fracture/rendering/shader.py) defines before this file:
//   float sf_object(vec3 p);             the object (local frame of every piece)
//   vec2 sf_pattern(vec3 p);             (cell id, wall distance), when SF_HAS_PATTERN
//   const float SF_PIECES[24 * n];       pieces: R^T rows, t, box lo, hi, tint, first plane, count, cell
//   const float SF_PLANES[4 * m];        half-spaces n.q <= o in piece frames
//   const float SF_NODES[8 * k];         BVH, depth first: lo, hi, skip, leaf
//   const int SF_N_NODES;
//   camera, scene and look constants (SF_EYE, SF_FWD, ..., SF_SUN_COLOR, ...)
// and after it mainImage() calls sf_render(fragCoord, iResolution.xy).
// Every step below matches the Taichi kernel, in the same order.

const float SF_BIG = 1e30;
// a ray's candidate pieces (sf_collect): per invocation, like the Taichi kernel's scratch rows
int sf_cand[SF_MAX_CANDIDATES];
float sf_cout[SF_MAX_CANDIDATES];

float sf_box_dist(vec3 p, vec3 lo, vec3 hi) {
    vec3 q = max(lo - p, p - hi);
    return length(max(q, 0.0));
}

float sf_box_sdf(vec3 p, vec3 lo, vec3 hi) {
    vec3 q = max(lo - p, p - hi);
    return length(max(q, 0.0)) + min(max(q.x, max(q.y, q.z)), 0.0);
}

vec3 sf_vec(int base) {
    return vec3(SF_PIECES[base], SF_PIECES[base + 1], SF_PIECES[base + 2]);
}

// distance bound of piece k at world point p; .y = 1 on a cut face
vec2 sf_piece(int k, vec3 p, float best) {
    int b = 24 * k;
    vec3 rel = p - sf_vec(b + 9);
    vec3 q = vec3(dot(sf_vec(b), rel), dot(sf_vec(b + 3), rel), dot(sf_vec(b + 6), rel));
    float d = sf_box_sdf(q, sf_vec(b + 12), sf_vec(b + 15));
    float interior = 0.0;
    if (d < best) {
        // the cheap terms first: the object (and the pattern) only when they could matter
        float wall = -SF_BIG;
        int first = int(SF_PIECES[b + 21]);
        int count = int(SF_PIECES[b + 22]);
        for (int j = first; j < first + count; j++) {
            wall = max(wall, SF_PLANES[4 * j] * q.x + SF_PLANES[4 * j + 1] * q.y + SF_PLANES[4 * j + 2] * q.z
                             - SF_PLANES[4 * j + 3]);
        }
        if (max(d, wall) < best) {
            float fo = sf_object(q) * SF_INV_LF;
#ifdef SF_HAS_PATTERN
            float cell = SF_PIECES[b + 23];
            if (cell >= 0.0) {
                vec2 cv = sf_pattern(q);
                float ct = cv.y * SF_INV_LP;
                if (abs(cv.x - cell) < 0.5) ct = -ct;
                wall = max(wall, ct);
            }
#endif
            d = max(d, max(fo, wall));
            if (wall > fo) interior = 1.0;
        } else {
            d = max(d, wall);
        }
    }
    return vec2(d, interior);
}

// scene distance at p (only >= 0: that piece alone); returns (d, piece, interior).
// ub: an upper bound of the answer (the last value plus the distance moved: the bound is
// 1-Lipschitz), so subtrees farther than it are skipped from the start
// nc >= 0: only the nc pieces listed by sf_collect whose boxes the ray has not left at tc
vec3 sf_scene(vec3 p, int only, float ub, int nc, float tc) {
    float best = ub;
    float best_id = -1.0;
    float best_in = 0.0;
    int n = 0;
    bool done = false;
    while (!done) {
        int k = -1;
        if (only >= 0) {
            k = only;
            done = true;
        } else if (nc >= 0) {
            if (n >= nc) {
                done = true;
            } else {
                if (sf_cout[n] >= tc) k = sf_cand[n];
                n += 1;
            }
        } else if (n >= SF_N_NODES) {
            done = true;
        } else if (sf_box_dist(p, vec3(SF_NODES[8 * n], SF_NODES[8 * n + 1], SF_NODES[8 * n + 2]),
                               vec3(SF_NODES[8 * n + 3], SF_NODES[8 * n + 4], SF_NODES[8 * n + 5])) < best) {
            k = int(SF_NODES[8 * n + 7]);
            n += 1;
        } else {
            n = int(SF_NODES[8 * n + 6]);
        }
        if (k >= 0) {
            vec2 r = sf_piece(k, p, best);
            if (r.x < best) {
                best = r.x;
                best_id = float(k);
                best_in = r.y;
            }
        }
    }
    return vec3(best, best_id, best_in);
}

// entry and exit t of the ray o + t rd through the box (x > y: missed)
vec2 sf_ray_box(vec3 o, vec3 rd, vec3 lo, vec3 hi) {
    vec3 inv = 1.0 / vec3(abs(rd.x) < 1e-12 ? 1e-12 : rd.x, abs(rd.y) < 1e-12 ? 1e-12 : rd.y,
                          abs(rd.z) < 1e-12 ? 1e-12 : rd.z);
    vec3 ta = (lo - o) * inv, tb = (hi - o) * inv;
    return vec2(max(max(min(ta.x, tb.x), min(ta.y, tb.y)), min(ta.z, tb.z)),
                min(min(max(ta.x, tb.x), max(ta.y, tb.y)), max(ta.z, tb.z)));
}

// the pieces whose world boxes, grown by grow, the ray o + t rd crosses for t_lo <= t <= t_hi
// (BVH order) with the t where it leaves each; returns their count, -1 past SF_MAX_CANDIDATES
// sf_first: the first t at which the ray is inside one of those boxes
float sf_first;

int sf_collect(vec3 o, vec3 rd, float t_lo, float t_hi, float grow) {
    int count = 0;
    sf_first = SF_BIG;
    int n = 0;
    while (n < SF_N_NODES) {
        vec2 ab = sf_ray_box(o, rd, vec3(SF_NODES[8 * n], SF_NODES[8 * n + 1], SF_NODES[8 * n + 2]) - grow,
                             vec3(SF_NODES[8 * n + 3], SF_NODES[8 * n + 4], SF_NODES[8 * n + 5]) + grow);
        if (max(ab.x, t_lo) <= min(ab.y, t_hi)) {
            int leaf = int(SF_NODES[8 * n + 7]);
            if (leaf >= 0) {
                if (count < SF_MAX_CANDIDATES) {
                    sf_cand[count] = leaf;
                    sf_cout[count] = min(ab.y, t_hi);
                }
                count += 1;
                sf_first = min(sf_first, max(ab.x, t_lo));
            }
            n += 1;
        } else {
            n = int(SF_NODES[8 * n + 6]);
        }
    }
    return count > SF_MAX_CANDIDATES ? -1 : count;
}

vec3 sf_sky(vec3 rd) {
    return SF_SKY_HORIZON + (SF_SKY_ZENITH - SF_SKY_HORIZON) * min(max(rd.z * 1.5, 0.0), 1.0);
}

vec3 sf_tet(int k) {
    if (k == 1) return vec3(-1.0, -1.0, 1.0);
    if (k == 2) return vec3(-1.0, 1.0, -1.0);
    if (k == 3) return vec3(1.0, 1.0, 1.0);
    return vec3(1.0, -1.0, -1.0);
}

// linear colour seen along the unit ray eye + t rd (pix: angular size of a pixel)
vec3 sf_sample(vec3 rd, float pix) {
    vec3 eye = SF_EYE;
    float size = SF_SIZE, gz = SF_GZ;
    float margin = 1e-4 * size;
    vec2 tt = sf_ray_box(eye, rd, SF_LO, SF_HI);
    float t0 = tt.x, t1 = tt.y;
    float tg = SF_BIG;
    if (SF_GROUND && rd.z < -1e-6) {
        tg = (gz - eye.z) / rd.z;
        if (tg < 0.0) tg = SF_BIG;
    }
    float t = max(t0, 0.0);
    float tlim = min(t1, tg);
    vec3 hp = eye, nrm = vec3(0.0, 0.0, 1.0);
    int hid = -1;
    float hin = 0.0, en = 0.0, d0 = 0.0, ao = 1.0, res = 1.0;
    bool hit = false;
    int nc = 0;
    if (t0 < t1 && t1 > 0.0 && SF_N_NODES > 0) {
        nc = sf_collect(eye, rd, t, tlim, 0.0);
        if (nc != 0) t = max(t, sf_first);  // no piece before its box: start there
    }
    if (t0 < t1 && t1 > 0.0 && SF_N_NODES > 0 && nc != 0) {
        int refine = 0;
        float ub = SF_BIG;
        for (int steps = 1; steps <= SF_MAX_STEPS; steps++) {
            vec3 p = eye + t * rd;
            vec3 s = sf_scene(p, -1, ub, nc, t);
            float eps = max(0.5 * pix * t, 1e-5 * size);
            if (s.x < eps && (s.x < 0.05 * eps || refine >= 8)) {
                hp = p;
                d0 = max(s.x, 0.0);
                hid = int(s.y);
                hin = s.z;
                en = max(0.05 * pix * t, 2e-5 * size);
                hit = true;
                break;
            }
            if (s.x < eps) refine += 1;
            t += s.x;
            ub = 2.0 * s.x + margin;
            if (t > tlim) break;
        }
    }
    if (hit) {
        vec3 nacc = vec3(0.0);
        for (int k = 0; k < 4; k++) nacc += sf_tet(k) * sf_scene(hp + en * sf_tet(k), hid, SF_BIG, -1, 0.0).x;
        nrm = normalize(nacc);
    } else if (tg < SF_BIG) {
        hp = eye + tg * rd;
        hid = -2;
        nrm = vec3(0.0, 0.0, 1.0);
        en = max(0.05 * pix * tg, 2e-5 * size);
    }
    if (hid != -1) {
        // taps farther from every piece than they rise see only the ground: ao = 1 exactly
        if (SF_AO && !(sf_box_dist(hp, SF_LO, SF_HI) > 2.0 * size * SF_AO_STEP * (float(SF_AO_TAPS) - 0.65) + d0)) {
            // the pieces that can come nearer to a tap than its height
            float top = size * SF_AO_STEP * (float(SF_AO_TAPS) - 0.65);
            int na = sf_collect(hp, nrm, 0.0, top, d0 + top + margin);
            float occ = 0.0, sca = 1.0;
            for (int k = 0; k < SF_AO_TAPS; k++) {
                float hk = size * SF_AO_STEP * (float(k) + 0.35);
                vec3 p = hp + nrm * hk;
                float dd = sf_scene(p, -1, d0 + hk + margin, na, -SF_BIG).x;
                if (SF_GROUND) dd = min(dd, p.z - gz);
                occ += (hk + d0 - dd) * sca;
                sca *= 0.8;
            }
            ao = min(max(1.0 - SF_AO_STRENGTH * occ / (size * SF_AO_STEP * float(SF_AO_TAPS)), SF_AO_FLOOR), 1.0);
        }
        // only surfaces facing the sun need their shadow ray
        if (SF_SHADOWS && dot(nrm, SF_SUN) > 0.0) {
            // march the shadow ray only where it is inside the scene's box
            vec3 so = hp + nrm * (2.0 * en);
            vec2 ss = sf_ray_box(so, SF_SUN, SF_LO, SF_HI);
            float s_end = min(ss.y, 1.5 * size);
            float st = max(0.01 * size, ss.x);
            float ub = SF_BIG;
            // pieces near enough to the shadow ray to darken it (the penumbra reaches st / SHADOW_K
            // from it; its faint outer part is cut at SF_PENUMBRA x the scene size)
            int ns = 0;
            if (st <= s_end) ns = sf_collect(so, SF_SUN, st, s_end, min(s_end / SF_SHADOW_K, SF_PENUMBRA * size));
            for (int k = 1; k <= SF_SHADOW_STEPS && st <= s_end && ns != 0; k++) {
                float d = sf_scene(so + SF_SUN * st, -1, ub, ns, st).x;
                res = min(res, SF_SHADOW_K * d / st);
                float step = min(max(d, SF_SHADOW_MIN_STEP * size), 0.08 * size);
                st += step;
                ub = d + step + margin;
                if (res < 0.002 || st > s_end) break;
            }
        }
    }
    vec3 col = sf_sky(rd);
    if (hid != -1) {
        float sha = max(min(res, 1.0), 0.0);
        vec3 base = SF_INTERIOR;
        float spec = 0.0;
        if (hid == -2) {
            float tile = SF_GROUND_TILE * size;
            float cx = floor(hp.x / tile) + floor(hp.y / tile);
            base = SF_GROUND_A;
            if (cx - 2.0 * floor(cx * 0.5) > 0.5) base = SF_GROUND_B;
        } else if (hin == 0.0) {
            base = sf_vec(24 * hid + 18);
            if (dot(nrm, SF_SUN) > 0.0) {
                vec3 refl = SF_SUN - 2.0 * dot(SF_SUN, nrm) * nrm;
                spec = SF_SPECULAR * pow(max(dot(refl, rd), 0.0), SF_SHININESS);
            }
        }
        float dif = max(dot(nrm, SF_SUN), 0.0) * sha;
        float amb = (0.55 + 0.45 * nrm.z) * ao;
        col = base * (SF_SUN_COLOR * dif + SF_SKY_AMBIENT * amb) + spec * sha;
        if (hid == -2) {
            float q = tg / (SF_FOG * size);
            float fog = 1.0 - exp(-q * q);
            col = col + (sf_sky(rd) - col) * fog;
        }
    }
    return col;
}

// colour (gamma encoded) of the pixel whose centre is fragCoord (origin bottom
// left): SF_SPP samples at the renderer's R2 offsets (row 0 at the top there)
vec3 sf_render(vec2 fragCoord, vec2 res_px) {
    float w = res_px.x, h = res_px.y;
    float pix = 2.0 * SF_TAN / h;
    float px = fragCoord.x - 0.5, py = h - fragCoord.y - 0.5;
    vec3 acc = vec3(0.0);
    for (int s = 0; s < SF_SPP; s++) {
        float ox = 0.5 + float(s) * 0.7548776662;
        float oy = 0.5 + float(s) * 0.5698402910;
        ox -= floor(ox);
        oy -= floor(oy);
        float u = (2.0 * (px + ox) / w - 1.0) * SF_TAN * (w / h);
        float v = (1.0 - 2.0 * (py + oy) / h) * SF_TAN;
        acc += sf_sample(normalize(SF_FWD + u * SF_RIGHT + v * SF_UP), pix);
    }
    return pow(min(max(acc / float(SF_SPP), 0.0), 1.0), vec3(SF_GAMMA));
}

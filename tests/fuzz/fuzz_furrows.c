/* Random-input driver for the furrow core, built with AddressSanitizer and UBSan by run_asan.sh.
 *
 * Every iteration draws a random grid (1 x 1 to a few hundred texels a side, sometimes very thin or
 * long), a random mesh whose coordinates, vectors and normals include NaN, +-Inf, zero, huge and
 * tiny values, out-of-range and repeated vertex indices and degenerate triangles, random
 * parameters (including NaN, negative and huge constants), and calls every entry point of
 * furrows.h on buffers allocated to exactly the size the API documents, so any out-of-bounds
 * access is caught by ASan. Usage: fuzz_furrows SECONDS [SEED]. Exit status 0 = no finding. */
#define _POSIX_C_SOURCE 200809L
#define FUZZ_NAME "fuzz_furrows"
#include "furrows.h"
#include "skeleton.h"
#include "gauss.h"
#include "fuzz_common.h"

int main(int argc, char **argv) {
    double seconds = argc > 1 ? atof(argv[1]) : 10.0;
    rs = argc > 2 ? strtoull(argv[2], NULL, 10) : (uint64_t)time(NULL);
    printf("fuzz_furrows: %.0f s, seed %llu, abi %d\n", seconds, (unsigned long long)rs, skv_abi_version());
    double t_end = now() + seconds;
    signal(SIGALRM, on_alarm);
    alarm((unsigned)(seconds + 60));
    long iters = 0, furrows = 0, segments = 0;
    while (now() < t_end) {
        iters++;
        int W, H;
        switch (rnd() % 7) {
        case 0: W = irange(1, 3); H = irange(1, 3); break;
        case 6: if (rnd() % 2) { W = 8192; H = irange(1, 2); } else { W = irange(1, 2); H = 8192; } break;
        case 1: W = irange(1, 600); H = irange(1, 4); break;
        case 2: W = irange(1, 4); H = irange(1, 600); break;
        default: W = irange(1, 160); H = irange(1, 160); break;
        }
        int weird = rnd() % 4 == 0;
        if (weird) { /* weird constants can make every step huge: keep those rounds small */
            if (W > 64) W = irange(1, 64);
            if (H > 64) H = irange(1, 64);
        }
        int periodic = (int)(rnd() % 3 == 0);
        int nv = irange(0, 60), nf = irange(0, 90);
        int sp = irange(0, 25); /* percentage of special values this round */
        skv_mesh m;
        double *uv = xmalloc(sizeof(double) * 2 * nv);
        int32_t *faces = xmalloc(sizeof(int32_t) * 3 * nf);
        double *d1 = xmalloc(sizeof(double) * 2 * nv), *d2 = xmalloc(sizeof(double) * 2 * nv);
        double *m1 = xmalloc(sizeof(double) * nv), *nrm = xmalloc(sizeof(double) * 3 * nv);
        double *fsc = xmalloc(sizeof(double) * nf);
        for (int i = 0; i < nv; i++) {
            double span = rnd() % 4 == 0 ? 3.0 : 1.3;
            uv[2 * i] = val(-0.3 * W, span * W, sp);
            uv[2 * i + 1] = val(-0.3 * H, span * H, sp);
            if (i > 0 && rnd() % 8 == 0) { uv[2 * i] = uv[2 * i - 2]; uv[2 * i + 1] = uv[2 * i - 1]; } /* duplicate */
            for (int k = 0; k < 2; k++) { d1[2 * i + k] = val(-2.5, 2.5, sp); d2[2 * i + k] = val(-2.5, 2.5, sp); }
            m1[i] = val(0.0, 2.0, sp);
            for (int k = 0; k < 3; k++) nrm[3 * i + k] = val(-1, 1, sp);
        }
        for (int f = 0; f < nf; f++) {
            for (int k = 0; k < 3; k++) {
                int v = nv ? irange(0, nv - 1) : 0;
                if (rnd() % 50 == 0) v = irange(-3, nv + 3); /* out of range */
                faces[3 * f + k] = v;
            }
            if (rnd() % 10 == 0) faces[3 * f + 2] = faces[3 * f + 1]; /* degenerate */
            fsc[f] = val(0.0, 3.0, sp);
        }
        m.nv = nv; m.nf = nf; m.uv = uv; m.faces = faces; m.width = W; m.height = H; m.periodic = periodic;

        size_t n = (size_t)W * H;
        int32_t *fid = xmalloc(sizeof(int32_t) * n);
        float *h0 = xmalloc(sizeof(float) * n), *img = xmalloc(sizeof(float) * n);
        int32_t *ids = xmalloc(sizeof(int32_t) * n), *ids2 = xmalloc(sizeof(int32_t) * n);
        uint8_t *mark = xmalloc(n), *mark2 = xmalloc(n);
        int64_t scap = irange(0, 40), gcap = irange(0, 200);
        double *seeds = xmalloc(sizeof(double) * 2 * (size_t)scap), *segs = xmalloc(sizeof(double) * 6 * (size_t)gcap);

        skv_params p;
        p.angle0 = weird ? val(-20, 20, 20) : 1.0; p.angle1 = weird ? val(-20, 20, 20) : -0.4;
        p.length0 = weird ? val(-50, 200, 20) : 4.0; p.length1 = weird ? val(-50, 50, 20) : 1.0;
        p.density0 = weird ? val(-10, 40, 20) : 1.0; p.density1 = weird ? val(-10, 40, 20) : 6.0;
        p.width0 = weird ? val(-10, 40, 20) : 0.0; p.width1 = weird ? val(-10, 40, 20) : 1.0;
        p.depth0 = weird ? val(-2, 2, 20) : 0.0; p.depth1 = weird ? val(-2, 2, 20) : 0.0;
        p.depth2 = weird ? val(-2, 2, 20) : 0.25;
        p.limit0 = weird ? val(-100, 100, 20) : 30.0; p.limit1 = weird ? val(-100, 100, 20) : -10.0;
        p.len_scale = val(0.1, 3.0, weird ? 10 : 0); p.width_scale = val(0.1, 3.0, weird ? 10 : 0);
        p.depth_scale = val(0.0, 2.0, weird ? 10 : 0); p.min_width = val(0.0, 5.0, weird ? 10 : 0);
        p.angle_dist = irange(-1, 4); p.order = irange(0, 1); p.profile = irange(-1, 3);
        p.compensate = irange(0, 1); p.centroids = irange(0, 1); p.pixels = irange(0, 1);
        p.max_segments = weird ? irange(0, 8) : irange(0, 60);

        skv_field fd[2];
        memset(fd, 0, sizeof fd);
        fd[0].dir = d1; fd[0].mag = m1; fd[0].face_scale = rnd() % 2 ? fsc : NULL; fd[0].seed = rnd();
        fd[0].img = h0; fd[0].ids = ids; fd[0].mark = mark;
        fd[0].seeds = scap ? seeds : NULL; fd[0].seeds_cap = scap; fd[0].segs = gcap ? segs : NULL; fd[0].segs_cap = gcap;
        /* a cancel flag, sometimes already set (the run must stop cleanly with SKV_ECANCELED) */
        static volatile int32_t cancel_flag;
        int with_cancel = rnd() % 4 == 0;
        cancel_flag = with_cancel && rnd() % 2;
        fd[0].cancel = with_cancel ? &cancel_flag : NULL;
        fd[1] = fd[0];
        fd[1].dir = d2; fd[1].seed = rnd(); fd[1].img = img;
        if (rnd() % 2) { fd[1].ids = ids2; fd[1].mark = mark2; }
        skv_stats st[2];
        int nfields = irange(0, 2);

        int rc = skv_face_ids(&m, fid);
        if (rc != SKV_OK) { fprintf(stderr, "skv_face_ids rc %d\n", rc); return 1; }
        if (rnd() % 2) {
            rc = skv_rasterize(&m, &p, fid, 1, fd, nfields, h0, st);
        } else {
            skv_locator *loc = NULL;
            rc = skv_locator_new(&m, &loc);
            if (rc == SKV_OK) {
                int th = irange(1, 2);
                rc = skv_rasterize_loc(loc, &p, fid, 0, fd, nfields, h0, st, th);
                if (rc == SKV_OK) rc = skv_rasterize_loc(loc, &p, fid, 0, fd, nfields, h0, st, 3 - th);
                skv_locator_free(loc);
            }
        }
        if (rc == SKV_ECANCELED && cancel_flag && nfields > 0) rc = SKV_OK; /* stopped as asked */
        if (rc != SKV_OK) { fprintf(stderr, "skv_rasterize rc %d\n", rc); return 1; }
        for (int k = 0; k < nfields; k++) { furrows += st[k].furrows; segments += st[k].segments; }
        for (size_t i = 0; i < n; i++) {
            if (!(h0[i] >= 0.0f && h0[i] <= 1.0f)) { fprintf(stderr, "height %g out of [0,1] at %zu\n", h0[i], i); return 1; }
            if (fid[i] < -1 || fid[i] >= nf) { fprintf(stderr, "bad face id %d\n", fid[i]); return 1; }
        }
        for (int64_t k = 0; k < (nfields ? st[0].segments : 0) && k < gcap; k++) {
            for (int c = 0; c < 4; c++)
                if (!isfinite(segs[6 * k + c])) { fprintf(stderr, "non-finite segment\n"); return 1; }
        }
        /* a field alone, on its own buffers (caller-zeroed) */
        if (nv > 0) {
            for (size_t i = 0; i < n; i++) { img[i] = 1.0f; ids2[i] = 0; mark2[i] = 0; }
            skv_field one = fd[1];
            one.img = img; one.ids = ids2; one.mark = mark2;
            rc = skv_draw_field(&m, fid, &p, &one, &st[0]);
            if (rc != SKV_OK) { fprintf(stderr, "skv_draw_field rc %d\n", rc); return 1; }
        }
        skv_apply_noise(h0, img, fid, n, val(0.0, 1.0, sp), rnd(), irange(1, 2));
        skv_apply_noise(img, img, fid, n, val(0.0, 1.0, sp), rnd(), irange(1, 2)); /* in place */
        { /* two heights' minimum and noise in one pass, against the minimum then skv_apply_noise */
            float *m0 = xmalloc(sizeof(float) * (n ? n : 1)), *m1 = xmalloc(sizeof(float) * (n ? n : 1));
            float *r0 = xmalloc(sizeof(float) * (n ? n : 1)), *r1 = xmalloc(sizeof(float) * (n ? n : 1));
            double kn = val(0.0, 1.0, sp);
            uint64_t ns = rnd();
            int64_t below = skv_min_noise(h0, img, m0, m1, fid, n, kn, ns, irange(1, 2)), rb = 0;
            for (size_t i = 0; i < n; i++) {
                float a = h0[i], b = img[i];
                r0[i] = a != a ? a : (b != b ? b : (a < b ? a : b));
                rb += r0[i] < 1.0f;
            }
            skv_apply_noise(r0, r1, fid, n, kn, ns, 1);
            if (below != rb || memcmp(m0, r0, sizeof(float) * n) || memcmp(m1, r1, sizeof(float) * n)) {
                fprintf(stderr, "skv_min_noise differs\n"); return 1;
            }
            free(m0); free(m1); free(r0); free(r1);
        }
        float *base = xmalloc(sizeof(float) * 3 * n), *w3 = xmalloc(sizeof(float) * 3 * n), *t3 = xmalloc(sizeof(float) * 3 * n);
        { /* gutters: random (also out-of-range) index pairs, 1 and 3 floats a texel, against a plain copy loop */
            int64_t gm = irange(0, (int)(2 * n + 3));
            int64_t *gd = xmalloc(sizeof(int64_t) * (gm ? gm : 1)), *gs = xmalloc(sizeof(int64_t) * (gm ? gm : 1));
            for (int64_t j = 0; j < gm; j++) { gd[j] = irange(-3, (int)n + 3); gs[j] = irange(-3, (int)n + 3); }
            int gk = rnd() % 2 ? 1 : 3;
            float *g = gk == 1 ? img : w3, *gref = xmalloc(sizeof(float) * 3 * (n ? n : 1));
            for (size_t i = 0; i < gk * n; i++) g[i] = (float)val(-1, 1, sp);
            memcpy(gref, g, sizeof(float) * gk * n);
            for (int64_t j = 0; j < gm; j++)
                if (gd[j] >= 0 && gd[j] < (int64_t)n && gs[j] >= 0 && gs[j] < (int64_t)n)
                    for (int c = 0; c < gk; c++) gref[gk * gd[j] + c] = gref[gk * gs[j] + c];
            if (skv_gather_texels(g, (int64_t)n, gk, gm, gd, gs) != 0) { fprintf(stderr, "gather rc\n"); return 1; }
            if (memcmp(g, gref, sizeof(float) * gk * n) != 0) { fprintf(stderr, "gather differs\n"); return 1; }
            if (skv_gather_texels(g, (int64_t)n, 0, gm, gd, gs) == 0) { fprintf(stderr, "gather k 0 accepted\n"); return 1; }
            free(gd); free(gs); free(gref);
        }
        volatile int *cf = with_cancel ? (volatile int *)&cancel_flag : NULL;
        rc = skv_base_normals(&m, fid, nrm, base, cf);
        if (rc == SKV_ECANCELED && cancel_flag) rc = skv_base_normals(&m, fid, nrm, base, NULL);
        if (rc != SKV_OK) { fprintf(stderr, "skv_base_normals rc %d\n", rc); return 1; }
        if (rnd() % 4 == 0) for (size_t i = 0; i < n; i++) img[i] = (float)val(0, 1, 30);
        rc = skv_perturb_normals(W, H, periodic, fid, base, img, val(-2, 2, sp), val(-2, 2, sp),
                                 rnd() % 3 ? w3 : NULL, rnd() % 3 ? t3 : NULL, irange(1, 2), cf);
        if (rc == SKV_ECANCELED && cancel_flag) rc = SKV_OK; /* stopped as asked; w3 and t3 are not read */
        if (rc != SKV_OK) { fprintf(stderr, "skv_perturb_normals rc %d\n", rc); return 1; }
        { /* the world map alone (four texels at a time) against the world map drawn with the tangent map */
            float *wa = xmalloc(sizeof(float) * 3 * (n ? n : 1)), *wb = xmalloc(sizeof(float) * 3 * (n ? n : 1));
            double ks = val(-2, 2, sp), kt = val(-2, 2, sp);
            int th = irange(1, 2);
            if (skv_perturb_normals(W, H, periodic, fid, base, img, ks, kt, wa, NULL, th, NULL) != SKV_OK ||
                skv_perturb_normals(W, H, periodic, fid, base, img, ks, kt, wb, t3, th, NULL) != SKV_OK ||
                memcmp(wa, wb, sizeof(float) * 3 * n)) {
                fprintf(stderr, "world map alone differs\n"); return 1;
            }
            free(wa); free(wb);
        }
        /* to object space with random (also NaN, zero) per-vertex frames */
        double *frames = xmalloc(sizeof(double) * 9 * (size_t)(nv > 0 ? nv : 1));
        for (int64_t i = 0; i < 9 * (int64_t)nv; i++) frames[i] = val(-2, 2, sp);
        float *o3 = xmalloc(sizeof(float) * 3 * n);
        float *n3 = xmalloc(sizeof(float) * 3 * n);
        for (size_t i = 0; i < 3 * n; i++) n3[i] = rnd() % 8 ? base[i] : (float)val(-2, 2, sp);
        rc = skv_frame_normals(&m, fid, frames, n3, o3, irange(1, 2), cf);
        if (rc == SKV_ECANCELED && cancel_flag) rc = skv_frame_normals(&m, fid, frames, n3, o3, irange(1, 2), NULL);
        if (rc != SKV_OK) { fprintf(stderr, "skv_frame_normals rc %d\n", rc); return 1; }
        for (size_t i = 0; i < 3 * n; i++)
            if (!(o3[i] >= -1.0001f && o3[i] <= 1.0001f)) { fprintf(stderr, "frame normal %g at %zu\n", o3[i], i); return 1; }
        /* gutter sources against a brute-force nearest inside texel (distances; ties may differ) */
        {
            int32_t *gs = xmalloc(sizeof(int32_t) * n);
            int32_t rad = irange(0, 6);
            rc = skv_gutter_sources(W, H, fid, rad, cf, gs);
            if (rc == SKV_ECANCELED && cancel_flag) rc = skv_gutter_sources(W, H, fid, rad, NULL, gs);
            if (rc != SKV_OK) { fprintf(stderr, "skv_gutter_sources rc %d\n", rc); return 1; }
            for (int32_t i = 0; i < H; i++)
                for (int32_t j = 0; j < W; j++) {
                    size_t t = (size_t)i * W + j;
                    int64_t best = -1;
                    if (fid[t] < 0) /* within the (2 rad + 1)^2 window: everything farther is excluded */
                        for (int32_t a = i - rad < 0 ? 0 : i - rad; a < H && a <= i + rad; a++)
                            for (int32_t b = j - rad < 0 ? 0 : j - rad; b < W && b <= j + rad; b++)
                                if (fid[(size_t)a * W + b] >= 0) {
                                    int64_t d = (int64_t)(a - i) * (a - i) + (int64_t)(b - j) * (b - j);
                                    if (d <= (int64_t)rad * rad && (best < 0 || d < best)) best = d;
                                }
                    if ((best < 0) != (gs[t] < 0)) { fprintf(stderr, "gutter source presence at %zu\n", t); return 1; }
                    if (gs[t] >= 0) {
                        if ((size_t)gs[t] >= n || fid[gs[t]] < 0) { fprintf(stderr, "gutter source %d not inside\n", gs[t]); return 1; }
                        int64_t a = gs[t] / W, b = gs[t] % W, d = (a - i) * (a - i) + (b - j) * (b - j);
                        if (d != best) { fprintf(stderr, "gutter source not nearest at %zu: %lld vs %lld\n", t, (long long)d, (long long)best); return 1; }
                    }
                }
            if (skv_gutter_sources(0, H, fid, rad, NULL, gs) != SKV_EINVAL || skv_gutter_sources(W, H, fid, -1, NULL, gs) != SKV_EINVAL) {
                fprintf(stderr, "bad gutter arguments accepted\n"); return 1;
            }
            free(gs);
        }
        free(frames); free(o3); free(n3);
        /* invalid arguments are refused, not crashed on */
        skv_mesh bad = m;
        bad.width = 0;
        if (skv_face_ids(&bad, fid) != SKV_EINVAL) { fprintf(stderr, "width 0 accepted\n"); return 1; }
        bad = m;
        bad.height = SKV_MAX_SIDE + 1;
        if (skv_rasterize(&bad, &p, fid, 1, fd, nfields, h0, st) != SKV_EINVAL) { fprintf(stderr, "huge accepted\n"); return 1; }
        if (skv_rasterize(&m, &p, fid, 1, NULL, 1, h0, st) != SKV_EINVAL) { fprintf(stderr, "NULL fields accepted\n"); return 1; }

        /* the skeleton kernels on a random binary image of this grid (values 0, 1 and others) */
        {
            size_t n = (size_t)W * (size_t)H;
            uint8_t *bw = xmalloc(n), *codes = xmalloc(n), *lut = xmalloc(4 * 256);
            int dens = irange(0, 100);
            for (size_t i = 0; i < n; i++) bw[i] = (uint8_t)(irange(0, 99) < dens ? (rnd() % 4 ? 1 : irange(2, 255)) : 0);
            for (int i = 0; i < 4 * 256; i++) lut[i] = (uint8_t)(rnd() % 3 == 0);
            if (skv_neighbour_codes(bw, H, W, codes) != SKV_OK) { fprintf(stderr, "codes refused\n"); return 1; }
            int rounds = skv_thin(bw, H, W, lut, irange(0, 50));
            if (rounds < 0 && rounds != SKV_ENOMEM) { fprintf(stderr, "thin refused\n"); return 1; }
            for (size_t i = 0; i < n; i++)
                if (bw[i] > 1) { fprintf(stderr, "thin left a value other than 0 / 1\n"); return 1; }
            int32_t *lab = xmalloc(n * sizeof *lab), *hi = xmalloc(n * sizeof *hi + 4), *lo = xmalloc(n * sizeof *lo + 4);
            size_t on = 0;
            for (size_t i = 0; i < n; i++) {
                lab[i] = (int32_t)(rnd() % 5 == 0 ? (int32_t)rnd() : irange(-2, 40));
                on += codes[i] & 1; /* any image will do for at: the pixels whose north neighbour was on */
            }
            for (size_t i = 0; i < n; i++) codes[i] &= 1;
            if (skv_neighbour_labels(lab, codes, H, W, hi, lo, on) != SKV_OK) { fprintf(stderr, "labels refused\n"); return 1; }
            for (size_t i = 0; i < on; i++)
                if (hi[i] < 0 || lo[i] <= 0) { fprintf(stderr, "neighbour label out of range\n"); return 1; }
            if ((on > 0 && skv_neighbour_labels(lab, codes, H, W, hi, lo, on - 1) != SKV_EINVAL) ||
                skv_neighbour_labels(lab, codes, H, W, hi, lo, on + 1) != SKV_EINVAL) {
                fprintf(stderr, "wrong neighbour label count accepted\n");
                return 1;
            }
            free(lab); free(hi); free(lo);
            if (skv_thin(bw, -H, W, lut, 1) != SKV_EINVAL || skv_thin(bw, H, W, lut, -1) != SKV_EINVAL ||
                skv_neighbour_codes(NULL, H, W, codes) != SKV_EINVAL) {
                fprintf(stderr, "bad skeleton arguments accepted\n");
                return 1;
            }
            free(bw); free(codes); free(lut);
        }
        /* the metrics' separable correlation: any radius (wider than the image too), any weights */
        {
            size_t n = (size_t)W * (size_t)H;
            int r = irange(0, 12);
            double *in = xmalloc(n * sizeof *in), *outc = xmalloc(n * sizeof *outc), *wt = xmalloc((size_t)(2 * r + 1) * sizeof *wt);
            for (size_t i = 0; i < n; i++) in[i] = val(-2.0, 2.0, sp);
            for (int i = 0; i < 2 * r + 1; i++) wt[i] = val(-1.0, 1.0, sp);
            int axis = irange(0, 1), sym = irange(-1, 1);
            if (skv_correlate_axis(in, H, W, axis, wt, r, sym, outc) != SKV_OK) { fprintf(stderr, "correlate refused\n"); return 1; }
            if (skv_correlate_axis(in, H, W, 2, wt, r, sym, outc) != SKV_EINVAL ||
                skv_correlate_axis(in, H, W, axis, wt, -1, sym, outc) != SKV_EINVAL ||
                skv_correlate_axis(NULL, H, W, axis, wt, r, sym, outc) != SKV_EINVAL) {
                fprintf(stderr, "bad correlate arguments accepted\n");
                return 1;
            }
            free(in); free(outc); free(wt);
        }

        free(base); free(w3); free(t3);
        free(uv); free(faces); free(d1); free(d2); free(m1); free(nrm); free(fsc);
        free(fid); free(h0); free(img); free(ids); free(ids2); free(mark); free(mark2); free(seeds); free(segs);
    }
    printf("fuzz_furrows: %ld iterations, %ld furrows, %ld segments, no finding\n", iters, furrows, segments);
    return 0;
}

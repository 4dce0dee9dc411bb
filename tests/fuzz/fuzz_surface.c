/* Random-input driver for the surface furrow core (surface.h), built with ASan + UBSan by run_asan.sh.
 *
 * Every iteration draws a random mesh (coordinates with NaN, +-Inf, zero, huge and tiny values;
 * out-of-range, repeated and degenerate indices; non-manifold fans of one edge; tiny faces), random
 * fields (NaN/Inf/zero/huge), random parameters (valid, weird or refused), and calls every entry
 * point on buffers of exactly the documented size, including projected layouts (the rasteriser's
 * fitted per-face maps, with and without a prebuilt index, on one and two threads: the same heights),
 * and traces each mesh again with face walks only in its searches (skv_surf_whole_search = 0: the same
 * records).
 * Usage: fuzz_surface SECONDS [SEED]. Exit 0 = no
 * finding. */
#define _POSIX_C_SOURCE 200809L
#define FUZZ_NAME "fuzz_surface"
#include "surface_internal.h" /* (skv_surf_whole_search) */
#include "fuzz_common.h"

#define FAIL(...) do { fprintf(stderr, "fuzz_surface: FINDING: " __VA_ARGS__); fputc('\n', stderr); return 1; } while (0)

int main(int argc, char **argv) {
    double seconds = argc > 1 ? atof(argv[1]) : 10.0;
    rs = argc > 2 ? strtoull(argv[2], NULL, 10) : (uint64_t)time(NULL);
    printf("fuzz_surface: %.0f s, seed %llu\n", seconds, (unsigned long long)rs);
    double t_end = now() + seconds;
    signal(SIGALRM, on_alarm);
    alarm((unsigned)(seconds + 60));
    long iters = 0, furrows = 0, points = 0;
    while (now() < t_end) {
        iters++;
        int grid = rnd() % 2; /* a regular grid (long walks) or a random soup */
        int gn = irange(2, 12), nv, nf;
        int sp = irange(0, 20);
        double scale = rnd() % 4 == 0 ? pow(10.0, irange(-8, 8)) : 10.0;
        if (grid) { nv = gn * gn; nf = 2 * (gn - 1) * (gn - 1) + irange(0, 6); }
        else { nv = irange(0, 50); nf = irange(0, 100); }
        double *V = xmalloc(sizeof(double) * 3 * nv), *d = xmalloc(sizeof(double) * 3 * nv);
        int32_t *F = xmalloc(sizeof(int32_t) * 3 * nf);
        for (int i = 0; i < nv; i++) {
            if (grid) {
                V[3 * i] = scale * (i % gn); V[3 * i + 1] = scale * (i / gn); V[3 * i + 2] = scale * 0.3 * unif();
                if ((int)(rnd() % 100) < sp) V[3 * i + rnd() % 3] = special();
            } else
                for (int c = 0; c < 3; c++) V[3 * i + c] = val(-scale, scale, sp);
            if (rnd() % 10 == 0) for (int c = 0; c < 3; c++) V[3 * i + c] = i ? V[3 * i + c - 3] + 1e-13 * c : 0; /* tiny */
            for (int c = 0; c < 3; c++) d[3 * i + c] = val(-2.5, 2.5, sp);
        }
        int k = 0;
        if (grid)
            for (int i = 0; i + 1 < gn && k + 2 <= nf; i++)
                for (int j = 0; j + 1 < gn && k + 2 <= nf; j++) {
                    int a = i * gn + j, b = a + 1, c = a + gn, e = c + 1;
                    F[3 * k] = a; F[3 * k + 1] = b; F[3 * k + 2] = e; k++;
                    F[3 * k] = a; F[3 * k + 1] = e; F[3 * k + 2] = c; k++;
                }
        for (; k < nf; k++) { /* random, degenerate, out of range, or a third face on an edge */
            for (int c = 0; c < 3; c++) F[3 * k + c] = nv ? irange(0, nv - 1) : 0;
            if (rnd() % 20 == 0) F[3 * k + rnd() % 3] = irange(-3, nv + 3);
            if (rnd() % 10 == 0) F[3 * k + 2] = F[3 * k + 1];
            if (k > 0 && rnd() % 4 == 0) { F[3 * k] = F[3 * (k - 1)]; F[3 * k + 1] = F[3 * (k - 1) + 1]; }
        }
        skv_surf_mesh *m = NULL;
        int rc = skv_surf_mesh_new(nv, nf, V, F, &m);
        if (rc != SKV_SURF_OK) FAIL("mesh_new rc %d", rc);
        int32_t *adj = xmalloc(sizeof(int32_t) * 3 * nf);
        if (skv_surf_mesh_adjacency(m, adj) != SKV_SURF_OK) FAIL("adjacency");
        for (int i = 0; i < 3 * nf; i++) if (adj[i] < -1 || adj[i] >= nf) FAIL("bad neighbour %d", adj[i]);

        skv_surf_params p;
        int weird = rnd() % 3 == 0;
        double L = scale * val(0.05, 1.5, 0);
        p.angle0 = weird ? val(-10, 10, 20) : 1.0; p.angle1 = weird ? val(-10, 10, 20) : -0.4;
        p.length0 = weird ? val(-L, 3 * L, 20) : 0.8 * L; p.length1 = weird ? val(-L, L, 20) : 0.2 * L;
        p.density0 = weird ? val(-L, 3 * L, 20) : 0.2 * L; p.density1 = weird ? val(-L, 3 * L, 20) : 1.2 * L;
        p.width0 = weird ? val(-L, L, 20) : 0.0; p.width1 = weird ? val(-L, L, 20) : 0.2 * L;
        p.depth0 = val(-1, 1, weird ? 20 : 0); p.depth1 = val(-1, 1, weird ? 20 : 0); p.depth2 = val(-1, 1, weird ? 20 : 0);
        p.limit0 = weird ? val(-50, 100, 20) : 30; p.limit1 = weird ? val(-50, 50, 20) : -10;
        p.seed_density = weird ? val(-1, 4, 20) / (scale * scale) : 2.0 / (L * L);
        p.angle_dist = irange(-1, 4); p.substeps = irange(0, 8); p.centroids = irange(0, 1);
        p.max_turn = rnd() % 4 == 0 ? 0.0 : val(-0.5, 4.0, weird ? 20 : 0);
        p.max_steps = irange(0, 300);
        /* keep each round small under the sanitizers: at most a few thousand seeds */
        double area = scale * scale * nv * 4.0;
        if (p.seed_density * area > 3000) p.seed_density = 3000 / area;
        int chk = skv_surf_check_params(m, &p);
        double sw = skv_surf_search_work(m, &p);
        if (!(sw >= 0.0)) FAIL("search work %g", sw);
        if (chk == SKV_SURF_OK && !(sw <= SKV_SURF_MAX_SEARCH_WORK)) FAIL("search work %g accepted", sw);
        volatile int cancel = rnd() % 8 == 0;
        skv_surf_furrows *fr = NULL;
        uint64_t tseed = rnd();
        rc = skv_surf_trace(m, d, tseed, &p, rnd() % 2 ? &cancel : NULL, &fr);
        int traced = rc == SKV_SURF_OK;
        if (chk != SKV_SURF_OK && rc != chk) FAIL("trace rc %d but check %d", rc, chk);
        if (rc == SKV_SURF_OK) { /* the searches over the piece's segments: the records of the face walks */
            skv_surf_whole_search = 0;
            skv_surf_furrows *fw = NULL;
            int rw = skv_surf_trace(m, d, tseed, &p, NULL, &fw);
            skv_surf_whole_search = 1;
            if (rw != SKV_SURF_OK) FAIL("trace with face walks only: rc %d", rw);
            if (fw->n_furrows != fr->n_furrows || fw->n_points != fr->n_points ||
                memcmp(fw->start, fr->start, sizeof(int64_t) * (fr->n_furrows + 1)) ||
                memcmp(fw->ends, fr->ends, sizeof(int32_t) * 2 * fr->n_furrows) ||
                memcmp(fw->face, fr->face, sizeof(int32_t) * fr->n_points) ||
                memcmp(fw->pos, fr->pos, sizeof(double) * 3 * fr->n_points) ||
                memcmp(fw->width, fr->width, sizeof(double) * fr->n_points) ||
                fw->stats.seeds_blocked != fr->stats.seeds_blocked)
                FAIL("the searches over the piece's segments change the records");
            skv_surf_furrows_free(fw);
        }
        if (rc == SKV_SURF_OK) {
            furrows += fr->n_furrows; points += fr->n_points;
            if (fr->start[0] != 0 || fr->start[fr->n_furrows] != fr->n_points) FAIL("offsets");
            for (int64_t i = 0; i < fr->n_points; i++) {
                if (fr->face[i] < 0 || fr->face[i] >= nf) FAIL("face %d", fr->face[i]);
                for (int c = 0; c < 3; c++) if (!isfinite(fr->pos[3 * i + c]) || !isfinite(fr->bary[3 * i + c])) FAIL("non-finite point");
            }
        } else if (rc != SKV_SURF_ECANCEL && rc != SKV_SURF_ELIMIT && rc != SKV_SURF_EINVAL) FAIL("trace rc %d", rc);

        /* rasterise the records (or forged ones) into a random raster */
        int64_t n = irange(0, 3000);
        int32_t *lf = xmalloc(sizeof(int32_t) * n);
        float *lb = xmalloc(sizeof(float) * 3 * n), *fp = xmalloc(sizeof(float) * n), *h = xmalloc(sizeof(float) * n);
        for (int64_t i = 0; i < n; i++) {
            lf[i] = nf ? irange(-2, nf + 1) : irange(-2, 2);
            for (int c = 0; c < 3; c++) lb[3 * i + c] = (float)val(0, 1, sp);
            fp[i] = (float)val(0, 2 * L, sp);
        }
        skv_surf_records rec;
        int64_t *fstart = NULL;
        int32_t *fface = NULL;
        double *fpos = NULL, *fw = NULL, *fd = NULL;
        if (rc == SKV_SURF_OK && rnd() % 2) {
            rec = (skv_surf_records){fr->n_furrows, fr->n_points, fr->start, fr->face, fr->pos, fr->width, fr->depth};
        } else { /* forged records: random points, faces out of range, NaN widths */
            int64_t nfu = irange(0, 20), np = irange(0, 200);
            fstart = xmalloc(sizeof(int64_t) * (nfu + 1));
            fface = xmalloc(sizeof(int32_t) * np);
            fpos = xmalloc(sizeof(double) * 3 * np); fw = xmalloc(sizeof(double) * np); fd = xmalloc(sizeof(double) * np);
            for (int64_t i = 0; i <= nfu; i++) fstart[i] = nfu ? np * i / nfu : 0;
            if (rnd() % 5 == 0 && nfu > 0) fstart[irange(0, (int)nfu)] = irange(-5, (int)np + 5);
            for (int64_t i = 0; i < np; i++) {
                fface[i] = irange(-2, nf + 1);
                for (int c = 0; c < 3; c++) fpos[3 * i + c] = val(-scale, scale, sp);
                fw[i] = val(0, L, sp); fd[i] = val(-0.5, 1.5, sp);
            }
            rec = (skv_surf_records){nfu, np, fstart, fface, fpos, fw, fd};
        }
        /* rows of a random width (0: one row; one that does not divide n is refused) */
        int64_t lw = rnd() % 4 == 0 ? irange(0, 70) : 0;
        for (int64_t w = irange(1, 60); lw == 0 && w > 1 && rnd() % 2; w--) if (n % w == 0) lw = w;
        skv_surf_layout lay = {n, lf, lb, rnd() % 3 ? fp : NULL, val(0, L, sp), lw, NULL};
        cancel = rnd() % 8 == 0;
        rc = skv_surf_rasterize(m, &rec, &lay, irange(-1, 3), irange(0, 3), &cancel, h);
        if (rc == SKV_SURF_OK)
            for (int64_t i = 0; i < n; i++) if (!(h[i] >= 0.0f && h[i] <= 1.0f)) FAIL("height %g", h[i]);
        if (rc != SKV_SURF_OK && rc != SKV_SURF_EINVAL && rc != SKV_SURF_ECANCEL) FAIL("rasterize rc %d", rc);
        if (lw > 0 && n % lw && rc != SKV_SURF_EINVAL) FAIL("width %lld of %lld texels accepted", (long long)lw, (long long)n);

        /* a projected layout (the faces' xy in texels, periodic or not): the fitted per-face maps;
         * with a prebuilt index, without, and on two threads the heights are the same */
        {
            int W2 = irange(1, 48), H2 = irange(1, 48), per = irange(0, 1);
            double *uv2 = xmalloc(sizeof(double) * 2 * (nv ? nv : 1)), s2 = val(0.2, 5, 0) * W2 / (scale * (gn + 1));
            for (int i = 0; i < nv; i++) { uv2[2 * i] = s2 * V[3 * i] + val(-1, 1, sp); uv2[2 * i + 1] = s2 * V[3 * i + 1] + val(-1, 1, sp); }
            int64_t n2 = (int64_t)W2 * H2;
            int32_t *fid2 = xmalloc(sizeof(int32_t) * n2);
            float *lb2 = xmalloc(sizeof(float) * 3 * n2), *fp2 = xmalloc(sizeof(float) * n2);
            float *h2a = xmalloc(sizeof(float) * n2), *h2b = xmalloc(sizeof(float) * n2);
            for (int64_t t = 0; t < n2; t++) { /* the first face whose xy holds the texel centre */
                double x = (double)(t % W2) + 0.5, y = (double)(H2 - t / W2) - 0.5;
                fid2[t] = -1;
                fp2[t] = (float)(rnd() % 16 == 0 ? val(0, 4 * L, sp) : L / s2);
                for (int f = 0; f < nf && fid2[t] < 0; f++) {
                    const int32_t *tr = F + 3 * f;
                    if (tr[0] < 0 || tr[0] >= nv || tr[1] < 0 || tr[1] >= nv || tr[2] < 0 || tr[2] >= nv) continue;
                    const double *p0 = uv2 + 2 * tr[0], *p1 = uv2 + 2 * tr[1], *p2 = uv2 + 2 * tr[2];
                    double det = (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p2[0] - p0[0]) * (p1[1] - p0[1]);
                    if (!(fabs(det) > 1e-12)) continue;
                    double b1 = ((x - p0[0]) * (p2[1] - p0[1]) - (p2[0] - p0[0]) * (y - p0[1])) / det;
                    double b2 = ((p1[0] - p0[0]) * (y - p0[1]) - (x - p0[0]) * (p1[1] - p0[1])) / det;
                    if (b1 >= 0 && b2 >= 0 && b1 + b2 <= 1) fid2[t] = f;
                }
                if (rnd() % 50 == 0) fid2[t] = irange(-2, nf + 1);
            }
            if (skv_surf_layout_bary(nv, uv2, nf, F, W2, H2, per, fid2, lb2, NULL) != SKV_SURF_OK) FAIL("layout_bary 2");
            if (rnd() % 8 == 0) lb2[3 * irange(0, (int)n2 - 1)] = (float)special();
            skv_surf_layout l2 = {n2, fid2, lb2, rnd() % 4 ? fp2 : NULL, L / s2, W2, NULL};
            skv_surf_layout_index *ix = NULL;
            int stop = 1; /* a cancel set before the build: stopped at its first row, nothing returned */
            int rcc = skv_surf_layout_index_new(m, &l2, SKV_SURF_POINT_STORE, &stop, &ix);
            if (rcc != SKV_SURF_ECANCEL || ix) FAIL("layout_index ignored a cancel: rc %d", rcc);
            /* with the texel points stored or not (at random): the same height as the temporary index's */
            int rci = skv_surf_layout_index_new(m, &l2, rnd() % 2 ? SKV_SURF_POINT_STORE : (int64_t)irange(0, 64), NULL, &ix);
            if (rci != SKV_SURF_OK) FAIL("layout_index rc %d", rci);
            int prof = irange(0, 2);
            int ra = skv_surf_rasterize(m, &rec, &l2, prof, 1, NULL, h2a);
            l2.index = ix;
            int rb = skv_surf_rasterize(m, &rec, &l2, prof, 2, NULL, h2b);
            if (ra != rb) FAIL("index changes rc %d -> %d", ra, rb);
            if (ra == SKV_SURF_OK)
                for (int64_t t = 0; t < n2; t++)
                    if (h2a[t] != h2b[t] || !(h2a[t] >= 0.0f && h2a[t] <= 1.0f)) FAIL("height %g / %g", h2a[t], h2b[t]);
            if (traced) { /* the trace drawn while traced: the records and the height of the two calls */
                float *h2c = xmalloc(sizeof(float) * n2), *h2r = xmalloc(sizeof(float) * n2);
                skv_surf_records rf = {fr->n_furrows, fr->n_points, fr->start, fr->face, fr->pos, fr->width, fr->depth};
                int rr = skv_surf_rasterize(m, &rf, &l2, prof, 1, NULL, h2r);
                skv_surf_layout l4 = l2;
                if (rnd() % 2) l4.index = NULL;
                skv_surf_furrows *fr2 = NULL;
                int rt = skv_surf_trace_draw(m, d, tseed, &p, &l4, prof, irange(1, 2), NULL, &fr2, h2c);
                if (rt != rr) FAIL("trace_draw rc %d, trace + rasterize %d", rt, rr);
                if (rt == SKV_SURF_OK) {
                    if (fr2->n_furrows != fr->n_furrows || fr2->n_points != fr->n_points ||
                        memcmp(fr2->pos, fr->pos, sizeof(double) * 3 * fr->n_points) ||
                        memcmp(fr2->start, fr->start, sizeof(int64_t) * (fr->n_furrows + 1)) ||
                        memcmp(fr2->width, fr->width, sizeof(double) * fr->n_points))
                        FAIL("trace_draw records differ");
                    for (int64_t t = 0; t < n2; t++) if (h2c[t] != h2r[t]) FAIL("trace_draw height %g / %g", h2c[t], h2r[t]);
                } else if (fr2) FAIL("trace_draw failed but returned records");
                skv_surf_furrows_free(fr2);
                fr2 = NULL;
                int stop2 = 1; /* cancelled: nothing returned, the height all 1 */
                int rcx = skv_surf_trace_draw(m, d, tseed, &p, &l4, prof, irange(1, 2), &stop2, &fr2, h2c);
                if (rcx == SKV_SURF_OK && fr->n_furrows > 0) FAIL("trace_draw ignored a cancel");
                if (rcx == SKV_SURF_ECANCEL)
                    for (int64_t t = 0; t < n2; t++) if (h2c[t] != 1.0f || fr2) FAIL("cancelled trace_draw left output");
                skv_surf_furrows_free(fr2);
                free(h2c); free(h2r);
            }
            skv_surf_layout l3 = l2;
            l3.width = W2 + 1;
            if (n2 % (W2 + 1) == 0 && skv_surf_rasterize(m, &rec, &l3, prof, 1, NULL, h2a) != SKV_SURF_EINVAL)
                FAIL("index of another layout accepted");
            skv_surf_layout_index_free(ix);
            free(uv2); free(fid2); free(lb2); free(fp2); free(h2a); free(h2b);
        }

        /* layout barycentrics over a random 2D layout */
        int W = irange(1, 40), H = irange(1, 40);
        double *uv = xmalloc(sizeof(double) * 2 * nv);
        for (int i = 0; i < 2 * nv; i++) uv[i] = val(-5, 45, sp);
        int32_t *fid = xmalloc(sizeof(int32_t) * W * H);
        float *bo = xmalloc(sizeof(float) * 3 * W * H);
        for (int i = 0; i < W * H; i++) fid[i] = irange(-2, nf + 1);
        int lper = irange(0, 1), with_c = rnd() % 4 == 0;
        int lrc = skv_surf_layout_bary(nv, uv, nf, F, W, H, lper, fid, bo, with_c ? &cancel : NULL);
        if (lrc == SKV_SURF_ECANCEL && with_c && cancel) lrc = skv_surf_layout_bary(nv, uv, nf, F, W, H, lper, fid, bo, NULL);
        if (lrc != SKV_SURF_OK) FAIL("layout_bary rc %d", lrc);
        for (int i = 0; i < 3 * W * H; i++) if (!(bo[i] >= 0.0f && bo[i] <= 1.0f)) FAIL("bary %g", bo[i]);
        if (skv_surf_layout_bary(nv, uv, nf, F, 0, H, 0, fid, bo, NULL) != SKV_SURF_EINVAL) FAIL("width 0 accepted");
        skv_surf_furrows *none = NULL;
        if (skv_surf_trace(m, d, 1, NULL, NULL, &none) != SKV_SURF_EINVAL || none) FAIL("NULL params accepted");

        free(uv); free(fid); free(bo);
        free(fstart); free(fface); free(fpos); free(fw); free(fd);
        free(lf); free(lb); free(fp); free(h);
        if (fr) skv_surf_furrows_free(fr);
        free(adj);
        skv_surf_mesh_free(m);
        free(V); free(d); free(F);
    }
    printf("fuzz_surface: %ld iterations, %ld furrows, %ld points, no finding\n", iters, furrows, points);
    return 0;
}

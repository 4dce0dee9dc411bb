/* skinviz surface furrows: the rasteriser into any layout (see surface.h).
 *
 * The trace's segments are first listed per face: each segment is handed to every face it can
 * reach within its half width plus half the largest texel footprint on that face, by a search over
 * neighbouring faces (so along the surface). A texel then looks only at its own face's list: the
 * cost is about texels x (segments near a face) + segments x (faces near a segment), and nothing of
 * the trace depends on the texel count. Each texel's depth is the furrow profile averaged over a box
 * of the texel's footprint across the furrow (closed-form integrals), so a furrow narrower than a
 * texel blurs to its mean instead of vanishing, and a fine map box-downsampled matches a coarse one. */
#include "surface_internal.h"

#include <pthread.h>
#include <stdlib.h>
#include <string.h>

typedef struct rseg { double a[3], ab[3], abl2, hw, depth; } rseg;

/* Integral of the unit profile (1 at the centre line) from 0 to v, half width h > 0 (odd in v). */
static inline double profile_integral(int profile, double v, double h) {
    double s = v < 0 ? -1.0 : 1.0, m = fabs(v) < h ? fabs(v) : h;
    switch (profile) {
    case SKV_PROFILE_V: return s * (m - m * m / (2.0 * h));
    case SKV_PROFILE_ROUND: return s * (m - m * m * m / (3.0 * h * h));
    default: return s * m;
    }
}

static inline double profile_value(int profile, double u, double h) {
    if (u > h) return 0.0;
    double q = u / h;
    switch (profile) {
    case SKV_PROFILE_V: return 1.0 - q;
    case SKV_PROFILE_ROUND: return 1.0 - q * q;
    default: return 1.0;
    }
}

/* The unit profile at distance u averaged over [u - s/2, u + s/2]. */
static inline double profile_box(int profile, double u, double h, double s) {
    if (!(h > 0.0)) return 0.0;
    if (!(s > 1e-9 * h)) return profile_value(profile, u, h);
    return (profile_integral(profile, u + 0.5 * s, h) - profile_integral(profile, u - 0.5 * s, h)) / s;
}

typedef struct raster_job {
    const skv_surf_mesh *m;
    const skv_surf_layout *lay;
    const rseg *segs;
    const int64_t *cstart;
    const int32_t *cand;
    int32_t profile;
    int64_t i0, i1;
    volatile int *cancel;
    float *height;
    int cancelled;
} raster_job;

static double texel_footprint(const skv_surf_layout *lay, int64_t i) {
    double s = lay->footprint ? (double)lay->footprint[i] : lay->footprint_scalar;
    return isfinite(s) && s > 0.0 ? (s < 1e100 ? s : 1e100) : 0.0;
}

static void *raster_band(void *arg) {
    raster_job *j = arg;
    const skv_surf_mesh *m = j->m;
    for (int64_t i = j->i0; i < j->i1; i++) {
        if (((i - j->i0) & 4095) == 0 && j->cancel && *j->cancel) { j->cancelled = 1; return NULL; }
        int32_t f = j->lay->face[i];
        if (f < 0 || f >= m->nf || !m->valid[f]) { j->height[i] = 1.0f; continue; }
        const float *bc = j->lay->bary + 3 * i;
        const int32_t *tri = m->F + 3 * (size_t)f;
        double x[3];
        for (int c = 0; c < 3; c++)
            x[c] = bc[0] * m->V[3 * (size_t)tri[0] + c] + bc[1] * m->V[3 * (size_t)tri[1] + c] +
                   bc[2] * m->V[3 * (size_t)tri[2] + c];
        if (!isfinite(x[0] + x[1] + x[2])) { j->height[i] = 1.0f; continue; }
        double s = texel_footprint(j->lay, i), best = 0.0;
        for (int64_t k = j->cstart[f]; k < j->cstart[f + 1]; k++) {
            const rseg *g = &j->segs[j->cand[k]];
            if (g->depth <= best) continue;
            double reach = g->hw + 0.5 * s, d2 = dist2_point_seg(x, g->a, g->ab, g->abl2);
            if (d2 >= reach * reach) continue;
            double v = g->depth * profile_box(j->profile, sqrt(d2), g->hw, s);
            if (v > best) best = v;
        }
        double h = 1.0 - best;
        j->height[i] = (float)(h < 0.0 ? 0.0 : (h > 1.0 ? 1.0 : h));
    }
    return NULL;
}

typedef struct { int64_t face; int32_t seg; } pair_t;

static int valid_records(const skv_surf_records *r) {
    if (r->n_furrows < 0 || r->n_points < 0) return 0;
    if (r->n_furrows > 0 && !r->start) return 0;
    if (r->n_points > 0 && (!r->face || !r->pos || !r->width || !r->depth)) return 0;
    if (r->n_furrows == 0) return 1;
    if (r->start[0] < 0) return 0;
    for (int64_t k = 0; k < r->n_furrows; k++)
        if (r->start[k + 1] < r->start[k]) return 0;
    return r->start[r->n_furrows] <= r->n_points;
}

int skv_surf_rasterize(const skv_surf_mesh *m, const skv_surf_records *r, const skv_surf_layout *lay,
                       int32_t profile, int threads, volatile int *cancel, float *height) {
    if (!m || !r || !lay || lay->n < 0 || (lay->n > 0 && (!lay->face || !lay->bary || !height))) return SKV_SURF_EINVAL;
    if (profile < 0 || profile > 2 || threads < 1 || !valid_records(r)) return SKV_SURF_EINVAL;
    size_t snf = m->nf > 0 ? (size_t)m->nf : 1;
    double *fpmax = calloc(snf, sizeof(double));
    uint8_t *has = calloc(snf, 1);
    if (!fpmax || !has) { free(fpmax); free(has); return SKV_SURF_ENOMEM; }
    for (int64_t i = 0; i < lay->n; i++) {
        int32_t f = lay->face[i];
        if (f < 0 || f >= m->nf || !m->valid[f]) continue;
        has[f] = 1;
        double s = texel_footprint(lay, i);
        if (s > fpmax[f]) fpmax[f] = s;
    }
    /* segments */
    int64_t nseg = 0;
    for (int64_t k = 0; k < r->n_furrows; k++) nseg += r->start[k + 1] - r->start[k] > 0 ? r->start[k + 1] - r->start[k] - 1 : 0;
    if (nseg > INT32_MAX) { free(fpmax); free(has); return SKV_SURF_EINVAL; }
    rseg *segs = malloc(sizeof(rseg) * (size_t)(nseg ? nseg : 1));
    int32_t *sface = malloc(sizeof(int32_t) * 2 * (size_t)(nseg ? nseg : 1));
    face_search fs = {0};
    int rc = SKV_SURF_OK;
    pair_t *pairs = NULL;
    int64_t npair = 0, cpair = 0, *cstart = NULL;
    int32_t *cand = NULL;
    if (!segs || !sface || face_search_init(&fs, m->nf) != SKV_SURF_OK) { rc = SKV_SURF_ENOMEM; goto out; }
    int64_t ns = 0;
    for (int64_t k = 0; k < r->n_furrows; k++)
        for (int64_t j = r->start[k]; j + 1 < r->start[k + 1]; j++) {
            const double *a = r->pos + 3 * j, *b = r->pos + 3 * (j + 1);
            double w = r->width[j], dep = r->depth[j];
            if (!isfinite(a[0] + a[1] + a[2] + b[0] + b[1] + b[2]) || !(w > 0.0) || !(w < 1e100) || !(dep > 0.0) ||
                !isfinite(dep))
                continue;
            rseg *g = &segs[ns];
            for (int c = 0; c < 3; c++) { g->a[c] = a[c]; g->ab[c] = b[c] - a[c]; }
            g->abl2 = dot3(g->ab, g->ab);
            g->hw = 0.5 * w;
            g->depth = dep < 1.0 ? dep : 1.0;
            sface[2 * ns] = r->face[j];
            sface[2 * ns + 1] = r->face[j + 1];
            ns++;
        }
    /* per-face candidate lists */
    for (int64_t k = 0; k < ns; k++) {
        if ((k & 1023) == 0 && cancel && *cancel) { rc = SKV_SURF_ECANCEL; goto out; }
        const rseg *g = &segs[k];
            if (++fs.cur == 0) { memset(fs.stamp, 0, sizeof(uint32_t) * snf); fs.cur = 1; }
        int32_t qh = 0, qt = 0;
        for (int e = 0; e < 2; e++) {
            int32_t f = sface[2 * k + e];
            if (f < 0 || f >= m->nf || !m->valid[f] || fs.stamp[f] == fs.cur) continue;
            fs.stamp[f] = fs.cur;
            fs.queue[qt++] = f;
        }
        while (qh < qt) {
            int32_t f = fs.queue[qh++];
            if (has[f]) {
                if (npair >= cpair) {
                    int64_t nc = cpair ? 2 * cpair : 4096;
                    pair_t *np = realloc(pairs, sizeof(pair_t) * (size_t)nc);
                    if (!np) { rc = SKV_SURF_ENOMEM; goto out; }
                    pairs = np; cpair = nc;
                }
                pairs[npair].face = f;
                pairs[npair].seg = (int32_t)k;
                npair++;
            }
            /* cross into a neighbour only where the segment's reach covers the shared edge */
            for (int e = 0; e < 3; e++) {
                int32_t h = m->nb[3 * (size_t)f + e];
                if (h < 0 || fs.stamp[h] == fs.cur) continue;
                const double *e0;
                double ev[3];
                face_edge(m, f, e, &e0, ev);
                double reach = g->hw + 0.5 * (fpmax[h] > fpmax[f] ? fpmax[h] : fpmax[f]);
                if (dist2_seg_seg(g->a, g->ab, g->abl2, e0, ev, dot3(ev, ev)) > reach * reach) continue;
                fs.stamp[h] = fs.cur;
                fs.queue[qt++] = h;
            }
        }
    }
    cstart = calloc(snf + 1, sizeof(int64_t));
    cand = malloc(sizeof(int32_t) * (size_t)(npair ? npair : 1));
    if (!cstart || !cand) { rc = SKV_SURF_ENOMEM; goto out; }
    for (int64_t k = 0; k < npair; k++) cstart[pairs[k].face + 1]++;
    for (size_t f = 0; f < snf; f++) cstart[f + 1] += cstart[f];
    {
        int64_t *fill = malloc(sizeof(int64_t) * snf);
        if (!fill) { rc = SKV_SURF_ENOMEM; goto out; }
        memcpy(fill, cstart, sizeof(int64_t) * snf);
        for (int64_t k = 0; k < npair; k++) cand[fill[pairs[k].face]++] = pairs[k].seg;
        free(fill);
    }
    free(pairs); pairs = NULL;
    {
        int nt = threads > 2 ? 2 : threads;
        if (lay->n < 65536) nt = 1;
        raster_job jobs[2];
        for (int t = 0; t < nt; t++) {
            jobs[t] = (raster_job){m, lay, segs, cstart, cand, profile, lay->n * t / nt, lay->n * (t + 1) / nt, cancel,
                                   height, 0};
        }
        pthread_t th;
        int started = 0;
        if (nt == 2) started = pthread_create(&th, NULL, raster_band, &jobs[1]) == 0;
        raster_band(&jobs[0]);
        if (nt == 2) {
            if (started) pthread_join(th, NULL);
            else raster_band(&jobs[1]);
        }
        for (int t = 0; t < nt; t++) if (jobs[t].cancelled) rc = SKV_SURF_ECANCEL;
    }
out:
    free(fpmax); free(has); free(segs); free(sface); free(pairs); free(cstart); free(cand);
    face_search_free(&fs);
    return rc;
}

int skv_surf_layout_bary(int32_t nuv, const double *uv, int32_t nf, const int32_t *faces, int32_t width,
                         int32_t height, int32_t periodic, const int32_t *faceid, float *out) {
    if (nuv < 0 || nf < 0 || width < 1 || height < 1 || width > 65536 || height > 65536) return SKV_SURF_EINVAL;
    if ((nuv > 0 && !uv) || (nf > 0 && !faces) || !faceid || !out) return SKV_SURF_EINVAL;
    for (int32_t i = 0; i < height; i++)
        for (int32_t j = 0; j < width; j++) {
            int64_t idx = (int64_t)i * width + j;
            float *o = out + 3 * idx;
            o[0] = o[1] = o[2] = 0.0f;
            int32_t f = faceid[idx];
            if (f < 0 || f >= nf) continue;
            const int32_t *t = faces + 3 * (size_t)f;
            if (t[0] < 0 || t[0] >= nuv || t[1] < 0 || t[1] >= nuv || t[2] < 0 || t[2] >= nuv) continue;
            const double *p0 = uv + 2 * (size_t)t[0], *p1 = uv + 2 * (size_t)t[1], *p2 = uv + 2 * (size_t)t[2];
            double det = (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p2[0] - p0[0]) * (p1[1] - p0[1]);
            if (!isfinite(det) || fabs(det) < 1e-300) continue;
            double y = height - i - 0.5, bestmin = -INFINITY, bb[3] = {0, 0, 0};
            for (int w = 0; w < (periodic ? 3 : 1); w++) {
                double x = j + 0.5 + (w == 1 ? width : (w == 2 ? -width : 0));
                double b1 = ((x - p0[0]) * (p2[1] - p0[1]) - (p2[0] - p0[0]) * (y - p0[1])) / det;
                double b2 = ((p1[0] - p0[0]) * (y - p0[1]) - (x - p0[0]) * (p1[1] - p0[1])) / det;
                double b0 = 1.0 - b1 - b2, mn = b0 < b1 ? (b0 < b2 ? b0 : b2) : (b1 < b2 ? b1 : b2);
                if (mn > bestmin) { bestmin = mn; bb[0] = b0; bb[1] = b1; bb[2] = b2; }
            }
            double sum = 0.0;
            for (int k = 0; k < 3; k++) { bb[k] = isfinite(bb[k]) && bb[k] > 0 ? bb[k] : 0.0; sum += bb[k]; }
            if (!(sum > 0)) continue;
            for (int k = 0; k < 3; k++) o[k] = (float)(bb[k] / sum);
        }
    return SKV_SURF_OK;
}

/* skinviz surface furrows: the rasteriser into any layout (see surface.h). About 1000 lines, over the
 * usual 500: the layout index, the two drawing phases and the streaming drawer (the end of the file:
 * furrows drawn while they are traced) share the per-face map, its bounds and the per-pair drawing;
 * the drawer can move to a file of its own once the index's types are in surface_internal.h.
 *
 * Per layout (skv_surf_layout_index_new, once): each face's texels, their box in the raster and
 * their first and last column in each of its rows, and the affine map from the face's plane to
 * texel coordinates, fitted to three of its texels' barycentrics, with its largest stretch and the
 * texels' largest distance from it (faces seen edge-on, whose texels fix no map, have their texels
 * listed instead), and, up to a size, each fitted face's texel points row by row (the drawing then
 * reads one block per face and row). Per call, phase 1: each trace segment (runs of nearly collinear
 * ones merged into one, SKV_SURF_MERGE_* of surface.h) is handed to every face it can reach
 * within its half width plus half the largest texel footprint on that face, by a search over
 * neighbouring faces (so along the surface, as the tracer's B is); the result is a list of segment
 * numbers per face (the segments are read from the records, never copied). Phase 2, face by face:
 * the surface points of the face's texels are computed once, then each segment reaching the face is
 * mapped into the raster and drawn into the face's texels whose centres lie within its capsule
 * there, widened by the stretch and the fit's error so that no texel within reach is missed (a
 * small capsule: each texel of its box in the face's columns tested; a wide one: the columns of its
 * slice of each row, computed). Each of those texels gets the exact 3D distance from its own
 * surface point to the segment, so the result is the same, bit for bit, as testing every texel
 * against every segment of its face's list (the method before); the cost is about segments x
 * (texels they cover), and nothing of the trace depends on the texel count. Each texel's depth is
 * the furrow profile averaged over a box of the texel's footprint across the furrow (closed-form
 * integrals), so a furrow narrower than a texel blurs to its mean instead of vanishing, and a fine
 * map box-downsampled matches a coarse one. The height is the minimum over segments of 1 - depth,
 * which is order-free: two threads share phase 1 by segments and phase 2 by bands of rows. */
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

static double texel_footprint(const skv_surf_layout *lay, int64_t i) {
    double s = lay->footprint ? (double)lay->footprint[i] : lay->footprint_scalar;
    return isfinite(s) && s > 0.0 ? (s < 1e100 ? s : 1e100) : 0.0;
}

/* ------------------------------------------------------------------------ layout index ----- */

/* Texel coordinates: texel (i, j) has its centre at (j + 0.5, H - i - 0.5) (x right, y up, as the
 * layouts' uv in texels). A face across the seam of a periodic layout has its columns unwrapped
 * (j + width for j < width / 2), so j0..j1 may pass width - 1. Faces seen edge-on have their few
 * texels on a line, which fixes no map: those are listed instead. */
typedef struct fmap {
    double c[2];           /* texel coordinates of the face's centroid, by the fitted map */
    double J[6];           /* the map's derivative: (x, y) = c + J (p - centroid), rows x then y */
    double grow;           /* its largest singular value: texels per unit of surface length */
    double slack;          /* texels: the face's texels' largest distance from the map, plus rounding */
    double fpmax;          /* the largest footprint among its texels */
    int32_t i0, i1, j0, j1; /* box of its texels (inclusive) */
    int32_t count;         /* its texels; 0: none */
    int32_t fit;           /* 1: c, J, grow, slack hold; 0: its texels are listed from tex[list] */
    int64_t list;
    int64_t span;          /* fitted faces: span[2 (span + i - i0)] .. [+1]: the columns of its texels in row i */
} fmap;

struct skv_surf_layout_index {
    const skv_surf_mesh *m;
    int64_t n, width, height;
    int32_t nf;
    fmap *f;               /* nf */
    int64_t *tex;          /* the texels of the faces without a fit (too few, on a line), by face */
    int32_t *span;         /* per fitted face and row of its box: first and last column of its texels there
                            * (unwrapped as j0..j1; first > last: none) */
    double *fp;            /* nf: fpmax of faces with texels, -1 for the others (dense, for the searches) */
    int32_t *order;        /* the faces with texels by bands of ORDER_ROWS rows, then by column: drawn in this
                            * order, neighbouring faces reuse each other's rows in the cache (the fitted
                            * faces' span rows and stored texels are laid out in it too) */
    int32_t norder;
    int32_t *rank;         /* nf: each face's place in order (-1: no texels) */
    struct xtex *xs;       /* NULL, or per fitted face and row of its box, for its columns span[0]..span[1]:
                            * each texel's barycentrics and footprint (see xtex), from xs + xoff[row's span
                            * index] */
    int64_t *xoff;
};

void skv_surf_layout_index_free(skv_surf_layout_index *ix) {
    if (!ix) return;
    free(ix->f); free(ix->tex); free(ix->span); free(ix->fp); free(ix->order); free(ix->rank); free(ix->xs);
    free(ix->xoff);
    free(ix);
}

static int layout_ok(const skv_surf_layout *lay) {
    if (lay->n < 0 || lay->width < 0 || (lay->n > 0 && (!lay->face || !lay->bary))) return 0;
    if (lay->width > 0 && lay->n % lay->width != 0) return 0;
    return lay->width <= INT32_MAX / 2 && (lay->width ? lay->n / lay->width : 1) <= INT32_MAX / 2 &&
           (lay->width > 0 || lay->n <= INT32_MAX / 2);
}

#define ORDER_ROWS 32

typedef struct okey { int64_t key; int32_t face; } okey;
static int cmp_okey(const void *pa, const void *pb) {
    const okey *a = pa, *b = pb;
    if (a->key != b->key) return a->key < b->key ? -1 : 1;
    return a->face < b->face ? -1 : (a->face > b->face);
}

/* Candidate texels of a face for the fit: the extremes of i, j, i + j and i - j over its texels
 * (columns unwrapped for a face across the seam). */
#define NCAND 8
typedef struct fbuild { int64_t cand[NCAND]; int64_t key[NCAND]; int32_t pj0, pj1, sj0, sj1; } fbuild;

static inline void cand_update(fbuild *b, int64_t t, int64_t i, int64_t j, int first) {
    int64_t v[4] = {i, j, i + j, i - j};
    for (int d = 0; d < 4; d++) {
        if (first || v[d] < b->key[2 * d]) { b->key[2 * d] = v[d]; b->cand[2 * d] = t; }
        if (first || v[d] > b->key[2 * d + 1]) { b->key[2 * d + 1] = v[d]; b->cand[2 * d + 1] = t; }
    }
}

/* Face f's corners (9 doubles: p_0, p_1, p_2). */
static inline const double *face_corners(const skv_surf_mesh *m, int32_t f) { return m->fr + (size_t)f * FR_SIZE + FR_P; }

/* The surface point of barycentrics bc on the face with corners P. */
static inline void texel_point(const double P[9], const float *bc, double x[3]) {
    for (int k = 0; k < 3; k++) x[k] = bc[0] * P[k] + bc[1] * P[3 + k] + bc[2] * P[6 + k];
}

/* Fit face f's map to three of its candidate texels (the widest triangle); 0 when they are too
 * close to a line or the result is not finite. */
static int fit_face(const skv_surf_mesh *m, const skv_surf_layout *lay, int64_t W, int64_t H, int32_t f,
                    const fbuild *b, int wrap, fmap *fm) {
    double px[NCAND], py[NCAND];
    for (int k = 0; k < NCAND; k++) {
        int64_t t = b->cand[k], i = t / W, j = t % W;
        if (wrap && 2 * j < W) j += W;
        px[k] = (double)j + 0.5;
        py[k] = (double)(H - i) - 0.5;
    }
    int best[3] = {0, 0, 0};
    double area = 0.0;
    for (int a = 0; a < NCAND; a++)
        for (int c = a + 1; c < NCAND; c++)
            for (int d = c + 1; d < NCAND; d++) {
                double ar = fabs((px[c] - px[a]) * (py[d] - py[a]) - (px[d] - px[a]) * (py[c] - py[a]));
                if (ar > area) { area = ar; best[0] = a; best[1] = c; best[2] = d; }
            }
    if (!(area >= 0.5)) return 0; /* texel centres: a non-degenerate triangle has twice-area >= 1 */
    double B[9], P[6];            /* B: column t = barycentrics of texel t; P: column t = its (x, y) */
    for (int t = 0; t < 3; t++) {
        const float *bc = lay->bary + 3 * b->cand[best[t]];
        for (int k = 0; k < 3; k++) B[3 * k + t] = bc[k];
        P[t] = px[best[t]];
        P[3 + t] = py[best[t]];
    }
    double inv[9];
    inv[0] = B[4] * B[8] - B[5] * B[7]; inv[1] = B[2] * B[7] - B[1] * B[8]; inv[2] = B[1] * B[5] - B[2] * B[4];
    inv[3] = B[5] * B[6] - B[3] * B[8]; inv[4] = B[0] * B[8] - B[2] * B[6]; inv[5] = B[2] * B[3] - B[0] * B[5];
    inv[6] = B[3] * B[7] - B[4] * B[6]; inv[7] = B[1] * B[6] - B[0] * B[7]; inv[8] = B[0] * B[4] - B[1] * B[3];
    double det = B[0] * inv[0] + B[1] * inv[3] + B[2] * inv[6];
    if (!(fabs(det) > 1e-12) || !isfinite(det)) return 0;
    double uv[6]; /* A = P B^-1: column k = texel coordinates of corner k */
    for (int r = 0; r < 2; r++)
        for (int k = 0; k < 3; k++)
            uv[2 * k + r] = (P[3 * r] * inv[k] + P[3 * r + 1] * inv[3 + k] + P[3 * r + 2] * inv[6 + k]) / det;
    const double *fr = m->fr + (size_t)f * FR_SIZE;
    for (int r = 0; r < 2; r++) {
        fm->c[r] = (uv[r] + uv[2 + r] + uv[4 + r]) / 3.0;
        for (int c = 0; c < 3; c++)
            fm->J[3 * r + c] = uv[r] * fr[FR_G + c] + uv[2 + r] * fr[FR_G + 3 + c] + uv[4 + r] * fr[FR_G + 6 + c];
    }
    double a = dot3(fm->J, fm->J), d = dot3(fm->J + 3, fm->J + 3), e = dot3(fm->J, fm->J + 3);
    double g2 = 0.5 * (a + d) + sqrt(0.25 * (a - d) * (a - d) + e * e);
    fm->grow = sqrt(g2) * (1.0 + 1e-9);
    int ok = isfinite(fm->grow) && isfinite(fm->c[0]) && isfinite(fm->c[1]) && fm->grow < 1e12 &&
             fabs(fm->c[0]) < 1e12 && fabs(fm->c[1]) < 1e12;
    for (int k = 0; k < 6; k++) ok = ok && isfinite(fm->J[k]);
    return ok;
}

/* List the texels of every face without a fit again (some fits were refused after pass 2). */
static int relist(const skv_surf_mesh *m, const skv_surf_layout *lay, int64_t W, int64_t H, volatile int *cancel,
                  skv_surf_layout_index *ix) {
    size_t snf = m->nf > 0 ? (size_t)m->nf : 1;
    int64_t nlist = 0;
    for (int32_t f = 0; f < m->nf; f++)
        if (ix->f[f].count && !ix->f[f].fit) { ix->f[f].list = nlist; nlist += ix->f[f].count; }
    int64_t *tex = malloc(sizeof(int64_t) * (size_t)(nlist ? nlist : 1)), *fill = calloc(snf, sizeof(int64_t));
    if (!tex || !fill) { free(tex); free(fill); return SKV_SURF_ENOMEM; }
    for (int64_t t = 0; t < W * H; t++) {
        if ((t & 4095) == 0 && cancel && *cancel) { free(tex); free(fill); return SKV_SURF_ECANCEL; }
        int32_t f = mesh_face(m, lay->face[t]);
        if (f >= 0 && m->valid[f] && !ix->f[f].fit) tex[ix->f[f].list + fill[f]++] = t;
    }
    free(fill);
    free(ix->tex);
    ix->tex = tex;
    return SKV_SURF_OK;
}

/* Has the caller asked to stop? (polled once per row of texels, or per 1024 faces) */
static inline int cancelled(volatile int *cancel) { return cancel && *cancel; }

/* Texel t's surface point (on the face with corners P) and footprint: xs[0..2], xs[3]. */
static inline void texel_at(const skv_surf_layout *lay, const double P[9], int64_t t, double xs[4]) {
    texel_point(P, lay->bary + 3 * t, xs);
    xs[3] = texel_footprint(lay, t);
}

/* A stored texel of a fitted face's row: the layout's barycentrics and its footprint as texel_footprint
 * gives it (a per-texel footprint is a float: exact in a double; with the layout's one footprint for all
 * texels, 0 here and that one where drawn), or -1 for another face's texel. Its point is texel_point's
 * of the face's corners, as drawn without the store: the same values, in 16 bytes (half of the point
 * itself: the drawing's reads of them are mostly cache misses). */
typedef struct xtex { float b[3], s; } xtex;

/* A stored texel's point and footprint, as texel_at's. */
static inline void xtex_at(const skv_surf_layout *lay, const xtex *x, const double P[9], double xs[4]) {
    texel_point(P, x->b, xs);
    xs[3] = lay->footprint ? (double)x->s : texel_footprint(lay, 0);
}

/* The fitted faces' texels (barycentrics and footprints, see xtex), stored face by face in the drawing
 * order (ix->order) and row by row (ix->xs): the rasteriser's face-by-face phase then reads the store
 * from start to end, and any drawing reads one contiguous block per face and row instead of the
 * layout's face, barycentric and footprint arrays at scattered rows (the streaming drawer visits
 * faces in the trace's order). At most store of them: above that, ix->xs stays NULL and the layout's
 * arrays are read as they are drawn (the same values). Out of memory is not an error. */
static int store_points(const skv_surf_mesh *m, const skv_surf_layout *lay, int64_t store, volatile int *cancel,
                        skv_surf_layout_index *ix) {
    int64_t nspan = 0, total = 0, W = ix->width;
    for (int32_t f = 0; f < m->nf; f++) {
        const fmap *fm = &ix->f[f];
        if (!fm->count || !fm->fit) continue;
        int64_t e = fm->span + (int64_t)fm->i1 - fm->i0 + 1;
        if (e > nspan) nspan = e;
        for (int64_t r = fm->span; r < e; r++)
            if (ix->span[2 * r] <= ix->span[2 * r + 1]) total += (int64_t)ix->span[2 * r + 1] - ix->span[2 * r] + 1;
    }
    if (total > store || nspan == 0) return SKV_SURF_OK;
    ix->xoff = malloc(sizeof(int64_t) * (size_t)nspan);
    ix->xs = skv_big_alloc(sizeof(xtex) * (size_t)(total ? total : 1));
    if (!ix->xoff || !ix->xs) { free(ix->xoff); free(ix->xs); ix->xoff = NULL; ix->xs = NULL; return SKV_SURF_OK; }
    int64_t o = 0;
    for (int32_t k = 0; k < ix->norder; k++) {
        int32_t f = ix->order[k];
        const fmap *fm = &ix->f[f];
        if (!fm->count || !fm->fit) continue;
        if ((k & 1023) == 0 && cancelled(cancel)) return SKV_SURF_ECANCEL;
        for (int64_t i = fm->i0; i <= fm->i1; i++) {
            int64_t r = fm->span + i - fm->i0;
            const int32_t *sp = ix->span + 2 * r;
            ix->xoff[r] = o;
            for (int64_t c = sp[0]; c <= sp[1]; c++, o++) {
                int64_t t = i * W + (c >= W ? c - W : c);
                xtex *x = ix->xs + o;
                if (lay->face[t] == m->ext[f]) {
                    memcpy(x->b, lay->bary + 3 * t, sizeof x->b);
                    x->s = lay->footprint ? (float)texel_footprint(lay, t) : 0.0f;
                } else {
                    x->b[0] = x->b[1] = x->b[2] = 0.0f;
                    x->s = -1.0f;
                }
            }
        }
    }
    return SKV_SURF_OK;
}

int skv_surf_layout_index_new(const skv_surf_mesh *m, const skv_surf_layout *lay, int64_t store,
                              volatile int *cancel, skv_surf_layout_index **out) {
    if (!out) return SKV_SURF_EINVAL;
    *out = NULL;
    if (!m || !lay || !layout_ok(lay)) return SKV_SURF_EINVAL;
    int64_t W = lay->width > 0 ? lay->width : (lay->n > 0 ? lay->n : 1), H = lay->n / W;
    size_t snf = m->nf > 0 ? (size_t)m->nf : 1;
    skv_surf_layout_index *ix = calloc(1, sizeof *ix);
    fbuild *fb = malloc(sizeof(fbuild) * snf);
    if (ix) {
        ix->f = skv_big_alloc(sizeof(fmap) * snf);
        if (ix->f) memset(ix->f, 0, sizeof(fmap) * snf);
        ix->fp = malloc(sizeof(double) * snf);
    }
    if (!ix || !ix->f || !ix->fp || !fb) { free(fb); skv_surf_layout_index_free(ix); return SKV_SURF_ENOMEM; }
    ix->m = m; ix->n = lay->n; ix->width = W; ix->height = H; ix->nf = m->nf;
    /* pass 1: count, boxes, candidates, largest footprint */
    for (int64_t i = 0; i < H; i++) {
        if (cancelled(cancel)) { free(fb); skv_surf_layout_index_free(ix); return SKV_SURF_ECANCEL; }
        for (int64_t j = 0; j < W; j++) {
            int64_t t = i * W + j;
            int32_t f = mesh_face(m, lay->face[t]);
            if (f < 0 || !m->valid[f]) continue;
            fmap *fm = &ix->f[f];
            fbuild *b = &fb[f];
            int32_t sj = (int32_t)(2 * j < W ? j + W : j);
            int first = fm->count++ == 0;
            if (first) {
                fm->i0 = (int32_t)i;
                b->pj0 = b->pj1 = (int32_t)j;
                b->sj0 = b->sj1 = sj;
            }
            fm->i1 = (int32_t)i;
            if (j < b->pj0) b->pj0 = (int32_t)j;
            if (j > b->pj1) b->pj1 = (int32_t)j;
            if (sj < b->sj0) b->sj0 = sj;
            if (sj > b->sj1) b->sj1 = sj;
            cand_update(b, t, i, j, first);
            double s = texel_footprint(lay, t);
            if (s > fm->fpmax) fm->fpmax = s;
        }
    }
    /* the fits */
    for (int32_t f = 0; f < m->nf; f++) {
        if ((f & 1023) == 0 && cancelled(cancel)) { free(fb); skv_surf_layout_index_free(ix); return SKV_SURF_ECANCEL; }
        fmap *fm = &ix->f[f];
        ix->fp[f] = fm->count ? fm->fpmax : -1.0;
        if (!fm->count) continue;
        const fbuild *b = &fb[f];
        int wrap = b->sj1 - b->sj0 < b->pj1 - b->pj0;
        fm->j0 = wrap ? b->sj0 : b->pj0;
        fm->j1 = wrap ? b->sj1 : b->pj1;
        if (wrap) { /* across the seam: the candidates again, in unwrapped columns */
            fbuild *bw = &fb[f];
            int first = 1;
            for (int64_t i = fm->i0; i <= fm->i1; i++)
                for (int64_t ju = fm->j0; ju <= fm->j1; ju++) {
                    int64_t t = i * W + (ju >= W ? ju - W : ju);
                    if (lay->face[t] != m->ext[f]) continue;
                    cand_update(bw, t, i, ju, first);
                    first = 0;
                }
        }
        fm->fit = fit_face(m, lay, W, H, f, b, wrap, fm);
    }
    free(fb);
    /* the drawing order (the fitted faces' rows and stored texels are laid out in it too) */
    okey *ok = malloc(sizeof(okey) * snf);
    ix->order = malloc(sizeof(int32_t) * snf);
    ix->rank = malloc(sizeof(int32_t) * snf);
    if (!ok || !ix->order || !ix->rank) { free(ok); skv_surf_layout_index_free(ix); return SKV_SURF_ENOMEM; }
    ix->norder = 0;
    for (int32_t f = 0; f < m->nf; f++)
        if (ix->f[f].count) {
            ok[ix->norder].key = (int64_t)(ix->f[f].i0 / ORDER_ROWS) * ((int64_t)1 << 32) + ix->f[f].j0;
            ok[ix->norder++].face = f;
        }
    qsort(ok, (size_t)ix->norder, sizeof(okey), cmp_okey);
    for (int32_t f = 0; f < m->nf; f++) ix->rank[f] = -1;
    for (int32_t k = 0; k < ix->norder; k++) { ix->order[k] = ok[k].face; ix->rank[ok[k].face] = k; }
    free(ok);
    int64_t nlist = 0;
    for (int32_t f = 0; f < m->nf; f++)
        if (ix->f[f].count && !ix->f[f].fit) { ix->f[f].list = nlist; nlist += ix->f[f].count; }
    int64_t nspan = 0;
    for (int32_t o = 0; o < ix->norder; o++) {
        fmap *fm = &ix->f[ix->order[o]];
        if (fm->fit) { fm->span = nspan; nspan += (int64_t)fm->i1 - fm->i0 + 1; }
    }
    ix->tex = malloc(sizeof(int64_t) * (size_t)(nlist ? nlist : 1));
    ix->span = skv_big_alloc(sizeof(int32_t) * 2 * (size_t)(nspan ? nspan : 1));
    if (!ix->tex || !ix->span) { skv_surf_layout_index_free(ix); return SKV_SURF_ENOMEM; }
    for (int64_t k = 0; k < nspan; k++) { ix->span[2 * k] = INT32_MAX; ix->span[2 * k + 1] = INT32_MIN; }
    /* pass 2: how far each fitted face's texels lie from its map, and their columns per row; the
     * others' texels listed */
    int64_t *fill = NULL;
    if (nlist) {
        fill = calloc(snf, sizeof(int64_t));
        if (!fill) { skv_surf_layout_index_free(ix); return SKV_SURF_ENOMEM; }
    }
    for (int64_t i = 0; i < H; i++) {
        if (cancelled(cancel)) { free(fill); skv_surf_layout_index_free(ix); return SKV_SURF_ECANCEL; }
        for (int64_t j = 0; j < W; j++) {
            int64_t t = i * W + j;
            int32_t f = mesh_face(m, lay->face[t]);
            if (f < 0 || !m->valid[f]) continue;
            fmap *fm = &ix->f[f];
            if (!fm->fit) { ix->tex[fm->list + fill[f]++] = t; continue; }
            int64_t ju = j < fm->j0 ? j + W : j;
            int32_t *sp = ix->span + 2 * (fm->span + i - fm->i0);
            if (ju < sp[0]) sp[0] = (int32_t)ju;
            if (ju > sp[1]) sp[1] = (int32_t)ju;
            double x[3], dx[3];
            texel_point(face_corners(m, f), lay->bary + 3 * t, x);
            if (!isfinite(x[0] + x[1] + x[2])) continue; /* never drawn into */
            sub3(dx, x, m->fr + (size_t)f * FR_SIZE + FR_C);
            double ex = fm->c[0] + dot3(fm->J, dx) - ((double)ju + 0.5);
            double ey = fm->c[1] + dot3(fm->J + 3, dx) - ((double)(H - i) - 0.5);
            double e = sqrt(ex * ex + ey * ey);
            if (e > fm->slack || e != e) fm->slack = e; /* NaN: refused below */
        }
    }
    free(fill);
    nlist = 0;
    for (int32_t f = 0; f < m->nf; f++) {
        fmap *fm = &ix->f[f];
        if (!fm->fit) continue;
        fm->slack += 1e-3 + 1e-9 * (fabs(fm->c[0]) + fabs(fm->c[1]));
        if (!(fm->slack < 1e9)) { fm->fit = 0; fm->list = -1; }
    }
    /* fits refused after all (their texels stray): list them too */
    int refused = 0;
    for (int32_t f = 0; f < m->nf; f++) refused |= ix->f[f].count && ix->f[f].list < 0;
    if (refused) {
        int rc = relist(m, lay, W, H, cancel, ix);
        if (rc != SKV_SURF_OK) { skv_surf_layout_index_free(ix); return rc; }
    }
    if (store_points(m, lay, store, cancel, ix) == SKV_SURF_ECANCEL) { skv_surf_layout_index_free(ix); return SKV_SURF_ECANCEL; }
    *out = ix;
    return SKV_SURF_OK;
}

/* ------------------------------------------------------------------------- rasterise ------- */

/* Does the segment from a to b of width w and depth dep draw anything (finite, with a width and a depth)? */
static inline int seg_good(const double a[3], const double b[3], double w, double dep) {
    return isfinite(a[0] + a[1] + a[2] + b[0] + b[1] + b[2]) && w > 0.0 && w < 1e100 && dep > 0.0 && isfinite(dep);
}

/* That segment as drawn. */
static inline void seg_make(const double a[3], const double b[3], double w, double dep, rseg *g) {
    for (int c = 0; c < 3; c++) { g->a[c] = a[c]; g->ab[c] = b[c] - a[c]; }
    g->abl2 = dot3(g->ab, g->ab);
    g->hw = 0.5 * w;
    g->depth = dep < 1.0 ? dep : 1.0;
}

/* The last point of the run of segments drawn as one from point j (segment j draws; the rule of
 * SKV_SURF_MERGE_*, surface.h), among the furrow's points before e1. */
static int64_t merge_end(const double *pos, const double *width, const double *depth, int64_t j, int64_t e1) {
    int64_t e = j + 1;
    double tol = SKV_SURF_MERGE_FRAC * width[j];
    while (e + 1 < e1 && e + 1 - j <= SKV_SURF_MERGE_RUN) {
        if (!seg_good(pos + 3 * e, pos + 3 * (e + 1), width[e], depth[e])) break;
        if (!(fabs(width[e] - width[j]) <= SKV_SURF_MERGE_WTOL * width[j]) ||
            !(fabs(depth[e] - depth[j]) <= SKV_SURF_MERGE_WTOL * depth[j]))
            break;
        double ab[3];
        sub3(ab, pos + 3 * (e + 1), pos + 3 * j);
        double l2 = dot3(ab, ab);
        int ok = l2 > 0.0;
        for (int64_t q = j + 1; ok && q <= e; q++) ok = dist2_point_seg(pos + 3 * q, pos + 3 * j, ab, l2) <= tol * tol;
        if (!ok) break;
        e++;
    }
    return e;
}

/* Segment j of r (points j and j + 1): does it draw anything? */
static inline int seg_ok(const skv_surf_records *r, int64_t j) {
    return seg_good(r->pos + 3 * j, r->pos + 3 * (j + 1), r->width[j], r->depth[j]);
}

/* The merged segment of r from point j to point e as drawn (read from the records where needed:
 * nothing is copied per face). */
static inline void seg_at(const skv_surf_records *r, int64_t j, int64_t e, rseg *g) {
    seg_make(r->pos + 3 * j, r->pos + 3 * e, r->width[j], r->depth[j], g);
}

typedef struct pair_t { int32_t seg, face; } pair_t;

typedef struct pair_list { pair_t *p; int64_t n, cap; } pair_list;

static int pair_push(pair_list *l, int32_t seg, int32_t face) {
    if (l->n >= l->cap) {
        int64_t nc = l->cap ? 2 * l->cap : 4096;
        pair_t *np = skv_big_grow(l->p, sizeof(pair_t) * (size_t)l->cap, sizeof(pair_t) * (size_t)nc);
        if (!np) return -1;
        l->p = np; l->cap = nc;
    }
    l->p[l->n].seg = seg;
    l->p[l->n].face = face;
    l->n++;
    return 0;
}

typedef struct raster_job {
    const skv_surf_mesh *m;
    const skv_surf_layout *lay;
    const skv_surf_layout_index *ix;
    const skv_surf_records *r;
    int caller_faces;       /* r's faces are the caller's numbers (else the mesh's) */
    const int32_t *sj, *se; /* the merged segments that draw: their first and last points */
    int64_t s0, s1;         /* phase 1: merged segments s0..s1-1 to hand to faces */
    pair_list pairs;        /* phase 1 output */
    const int64_t *pstart;  /* phase 2 input: the segments reaching face f are plist[pstart[f]..pstart[f+1]) */
    const int32_t *plist;
    int64_t r0, r1;         /* phase 2: rows drawn */
    int32_t profile;
    volatile int *cancel;
    float *height;
    int err;
} raster_job;

/* The faces segment g (from face fa to face fb) reaches within its half width plus half the largest
 * footprint of the faces on either side of each edge it crosses, by a search over neighbours (so
 * along the surface); listed in fs->queue (faces without texels too: the search passes through
 * them), their count returned. */
static int32_t reach_faces(const skv_surf_mesh *m, const double *fp, face_search *fs, const rseg *g, int32_t fa,
                           int32_t fb) {
    if (++fs->cur == 0) { memset(fs->stamp, 0, sizeof(uint32_t) * (size_t)m->nf); fs->cur = 1; }
    int32_t qh = 0, qt = 0;
    for (int e = 0; e < 2; e++) {
        int32_t f = e ? fb : fa;
        if (f < 0 || f >= m->nf || !m->valid[f] || fs->stamp[f] == fs->cur) continue;
        fs->stamp[f] = fs->cur;
        fs->queue[qt++] = f;
    }
    while (qh < qt) {
        int32_t f = fs->queue[qh++];
        /* cross into a neighbour only where the segment's reach covers the shared edge; first a
         * bound from below: the distance to the edge's line in the face's plane, from the
         * barycentric coordinate of the segment's ends (exact test only where it may pass) */
        const double *fr = m->fr + (size_t)f * FR_SIZE;
        double da[3];
        sub3(da, g->a, fr + FR_C);
        double tiny = 1e-12 * (fabs(da[0]) + fabs(da[1]) + fabs(da[2]) + fabs(g->ab[0]) + fabs(g->ab[1]) + fabs(g->ab[2]));
        for (int e = 0; e < 3; e++) {
            int32_t h = m->nb[3 * (size_t)f + e];
            if (h < 0 || fs->stamp[h] == fs->cur) continue;
            double fpm = fp[h] > fp[f] ? fp[h] : fp[f];
            double reach = g->hw + 0.5 * (fpm > 0.0 ? fpm : 0.0);
            const double *ge = fr + FR_G + 3 * e;
            double ba = 1.0 / 3.0 + dot3(ge, da), bb = ba + dot3(ge, g->ab), bm = ba < bb ? ba : bb;
            double rr = reach * (1.0 + 1e-9) + tiny;
            if (bm > 0.0 && bm * bm > rr * rr * fr[FR_GG + e]) continue;
            const double *e0;
            double ev[3];
            face_edge(m, f, e, &e0, ev);
            if (dist2_seg_seg(g->a, g->ab, g->abl2, e0, ev, fr[FR_EE + e]) > reach * reach) continue;
            fs->stamp[h] = fs->cur;
            fs->queue[qt++] = h;
        }
    }
    return qt;
}

/* Phase 1: the faces each segment reaches (within its half width plus half a footprint). */
static void *hand_out(void *arg) {
    raster_job *j = arg;
    const skv_surf_mesh *m = j->m;
    const double *fp = j->ix->fp;
    face_search fs;
    if (face_search_init(&fs, m->nf) != SKV_SURF_OK) { j->err = SKV_SURF_ENOMEM; return NULL; }
    /* about three faces per segment: rarely grown */
    j->pairs.cap = 4 * (j->s1 - j->s0) + 1024;
    j->pairs.p = skv_big_alloc(sizeof(pair_t) * (size_t)j->pairs.cap);
    if (!j->pairs.p) { j->pairs.cap = 0; j->err = SKV_SURF_ENOMEM; face_search_free(&fs); return NULL; }
    for (int64_t k = j->s0; k < j->s1 && !j->err; k++) {
        if (((k - j->s0) & 1023) == 0 && j->cancel && *j->cancel) { j->err = SKV_SURF_ECANCEL; break; }
        rseg seg;
        seg_at(j->r, j->sj[k], j->se[k], &seg);
        int32_t fa = j->r->face[j->sj[k]], fb = j->r->face[j->se[k]];
        if (j->caller_faces) { fa = mesh_face(m, fa); fb = mesh_face(m, fb); }
        int32_t nq = reach_faces(m, fp, &fs, &seg, fa, fb);
        for (int32_t q = 0; q < nq; q++)
            if (fp[fs.queue[q]] >= 0.0 && pair_push(&j->pairs, (int32_t)k, fs.queue[q])) { j->err = SKV_SURF_ENOMEM; break; }
    }
    face_search_free(&fs);
    return NULL;
}

/* ceil(x) and floor(x) within [lo, hi]; NaN gives lo (integer arithmetic: no libm call per pair). */
static inline int32_t ceil_in(double x, int32_t lo, int32_t hi) {
    if (!(x > (double)lo - 1.0)) return lo;
    if (x > (double)hi) return hi;
    int32_t i = (int32_t)x; /* lo - 1 < x <= hi: in range; truncated towards 0 */
    return (double)i < x ? i + 1 : i;
}
static inline int32_t floor_in(double x, int32_t lo, int32_t hi) {
    if (!(x >= (double)lo)) return lo;
    if (x >= (double)hi + 1.0) return hi;
    int32_t i = (int32_t)x;
    return (double)i > x ? i - 1 : i;
}

/* Draw segment g into texel t, whose point and footprint are xs. */
static inline void draw_at(const raster_job *j, const rseg *g, const double xs[4], int64_t t) {
    double s = xs[3], reach = g->hw + 0.5 * s, d2 = dist2_point_seg(xs, g->a, g->ab, g->abl2);
    if (!(d2 < reach * reach)) return;
    double h = 1.0 - g->depth * profile_box(j->profile, sqrt(d2), g->hw, s);
    float hv = (float)(h < 0.0 ? 0.0 : (h > 1.0 ? 1.0 : h));
    if (hv < j->height[t]) j->height[t] = hv;
}

/* The texels of the face being drawn, their points computed once for all its segments: slot
 * (i - i0) * bw + (column - j0) of xs for a fitted face (its box from row i0, bw columns from j0),
 * slot k for the k-th listed texel of the others. xs NULL: computed per segment. */
typedef struct face_cache { double *xs; int64_t i0, j0, bw; } face_cache;

/* Draw segment g into texel t, stored as x in the face with corners P (nothing for another face's). */
static inline void draw_stored(const raster_job *j, const rseg *g, const double P[9], const xtex *x, int64_t t) {
    if (!(x->s >= 0.0f)) return;
    double xs[4];
    xtex_at(j->lay, x, P, xs);
    draw_at(j, g, xs, t);
}

/* Draw segment g into texel t of the face with corners P, in row i and (unwrapped) column c. */
static inline void draw_texel(const raster_job *j, const face_cache *fc, const rseg *g, const double P[9], int64_t t,
                              int64_t i, int64_t c) {
    if (fc->xs) { draw_at(j, g, fc->xs + 4 * ((i - fc->i0) * fc->bw + (c - fc->j0)), t); return; }
    double xs[4];
    texel_at(j->lay, P, t, xs);
    draw_at(j, g, xs, t);
}

/* Draw segment g into the texels of face f in columns j0..j1 of row i. */
static inline void draw_span(const raster_job *j, const face_cache *fc, const rseg *g, int32_t f, const double P[9],
                             int64_t i, int32_t j0, int32_t j1) {
    int64_t W = j->ix->width;
    const int32_t *face = j->lay->face + i * W, fe = j->m->ext[f]; /* (the layout has the caller's numbers) */
    for (int32_t c = j0; c <= j1; c++) {
        int32_t cc = c >= W ? c - (int32_t)W : c;
        if (face[cc] == fe) draw_texel(j, fc, g, P, i * W + cc, i, c);
    }
}

/* [lo, hi] within [*xl, *xr] widened to take it in. */
static inline void take_in(double lo, double hi, double *xl, double *xr) {
    if (lo < *xl) *xl = lo;
    if (hi > *xr) *xr = hi;
}

/* The x range, relative to the segment's start, of the points at height v above its start within rad
 * of the 2D segment from (0, 0) to (px, py) (dd = px^2 + py^2): the capsule's slice at that height, an
 * interval as the capsule is convex: the two end discs' slices and the middle part's (within rad of
 * the line, projection inside the segment). Returns 0 when it is empty. */
static inline int capsule_slice(double px, double py, double dd, double rad, double v, double *xl, double *xr) {
    *xl = INFINITY; *xr = -INFINITY;
    double r2 = rad * rad, q = r2 - v * v;
    if (q >= 0.0) { q = sqrt(q); take_in(-q, q, xl, xr); }
    q = r2 - (v - py) * (v - py);
    if (q >= 0.0) { q = sqrt(q); take_in(px - q, px + q, xl, xr); }
    if (dd > 0.0) { /* 0 <= u px + v py <= dd and |u py - v px| <= rad |p| */
        double lo = -INFINITY, hi = INFINITY, rl = rad * sqrt(dd);
        if (px != 0.0) {
            double u0 = -v * py / px, u1 = (dd - v * py) / px;
            lo = u0 < u1 ? u0 : u1; hi = u0 < u1 ? u1 : u0;
        } else if (v * py < 0.0 || v * py > dd) lo = INFINITY;
        if (py != 0.0) {
            double u0 = (v * px - rl) / py, u1 = (v * px + rl) / py;
            if (u0 > u1) { double s = u0; u0 = u1; u1 = s; }
            if (u0 > lo) lo = u0;
            if (u1 < hi) hi = u1;
        } else if (fabs(v * px) > rl) lo = INFINITY;
        if (lo <= hi) take_in(lo, hi, xl, xr);
    }
    return *xl <= *xr;
}

/* Boxes at least this many texels wide are drawn row by row over the capsule's slices. */
#define SLICE_MIN 12.0
/* Faces whose box (in the band) has at most this many texels have their points cached. */
#define CACHE_TEXELS 16384

/* Segment g drawn into the texels of face f (its index fm, corners P) in rows i0..i1 (within the face's
 * box); a listed face's texels with index in [tlo, thi). */
static void draw_pair(const raster_job *j, const face_cache *fc, const rseg *g, int32_t f, const fmap *fm,
                      const double P[9], int32_t i0, int32_t i1, int64_t tlo, int64_t thi) {
    const skv_surf_mesh *m = j->m;
    const skv_surf_layout_index *ix = j->ix;
    double H = (double)ix->height;
    int64_t W = ix->width;
    int32_t fe = m->ext[f]; /* f in the layout (the caller's number) */
    if (!fm->fit) {
        const int64_t *tl = ix->tex + fm->list;
        for (int32_t q2 = 0; q2 < fm->count; q2++)
            if (tl[q2] >= tlo && tl[q2] < thi) draw_texel(j, fc, g, P, tl[q2], 0, q2);
        return;
    }
    double pa[2], pd[2], da[3];
    sub3(da, g->a, m->fr + (size_t)f * FR_SIZE + FR_C);
    pa[0] = fm->c[0] + dot3(fm->J, da); pa[1] = fm->c[1] + dot3(fm->J + 3, da);
    pd[0] = dot3(fm->J, g->ab); pd[1] = dot3(fm->J + 3, g->ab);
    double rad = fm->grow * (g->hw + 0.5 * fm->fpmax) + fm->slack;
    if (!(fabs(pa[0]) + fabs(pa[1]) + fabs(pd[0]) + fabs(pd[1]) + rad < 1e9)) { /* far out: the whole box */
        for (int64_t i = i0; i <= i1; i++) draw_span(j, fc, g, f, P, i, fm->j0, fm->j1);
        return;
    }
    /* the rows of the capsule, in each the columns of its slice (its texel centres within the
     * capsule, by a margin over rounding: rad holds 1e-3 texels of slack) that are the face's */
    double ylo = (pd[1] < 0 ? pa[1] + pd[1] : pa[1]) - rad, yhi = (pd[1] < 0 ? pa[1] : pa[1] + pd[1]) + rad;
    int32_t a0 = ceil_in(H - 0.5 - yhi, i0, i1 + 1), a1 = floor_in(H - 0.5 - ylo, i0 - 1, i1);
    double dd = pd[0] * pd[0] + pd[1] * pd[1], radw = rad + 1e-6;
    double xlo = (pd[0] < 0 ? pa[0] + pd[0] : pa[0]) - rad, xhi = (pd[0] < 0 ? pa[0] : pa[0] + pd[0]) + rad;
    if (xhi - xlo < SLICE_MIN) { /* a small box: each texel centre tested against the capsule */
        int32_t b0 = ceil_in(xlo - 0.5, fm->j0, fm->j1 + 1), b1 = floor_in(xhi - 0.5, fm->j0 - 1, fm->j1);
        double idd = dd > 0.0 ? 1.0 / dd : 0.0, rad2 = rad * rad;
        for (int32_t i = a0; i <= a1; i++) {
            const int32_t *sp = ix->span + 2 * (fm->span + i - fm->i0);
            const int32_t *face = j->lay->face + i * W;
            int32_t c0 = b0 > sp[0] ? b0 : sp[0], c1 = b1 < sp[1] ? b1 : sp[1];
            double dy = H - 0.5 - i - pa[1];
            int64_t xb = ix->xs ? ix->xoff[fm->span + i - fm->i0] - sp[0] : 0; /* column c: stored texel xb + c */
            for (int32_t c = c0; c <= c1; c++) {
                double dx = c + 0.5 - pa[0], t = (dx * pd[0] + dy * pd[1]) * idd;
                t = t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
                double ex = dx - t * pd[0], ey = dy - t * pd[1];
                if (ex * ex + ey * ey > rad2) continue;
                int32_t cc = c >= W ? c - (int32_t)W : c;
                if (ix->xs) draw_stored(j, g, P, ix->xs + xb + c, i * W + cc);
                else if (face[cc] == fe) draw_texel(j, fc, g, P, i * W + cc, i, c);
            }
        }
        return;
    }
    for (int32_t i = a0; i <= a1; i++) {
        const int32_t *sp = ix->span + 2 * (fm->span + i - fm->i0);
        double xl, xr;
        if (sp[0] > sp[1] || !capsule_slice(pd[0], pd[1], dd, radw, H - 0.5 - i - pa[1], &xl, &xr)) continue;
        int32_t c0 = ceil_in(pa[0] + xl - 0.5, sp[0], sp[1] + 1);
        int32_t c1 = floor_in(pa[0] + xr - 0.5, sp[0] - 1, sp[1]);
        const int32_t *face = j->lay->face + i * W;
        int64_t xb = ix->xs ? ix->xoff[fm->span + i - fm->i0] - sp[0] : 0;
        for (int32_t c = c0; c <= c1; c++) {
            int32_t cc = c >= W ? c - (int32_t)W : c;
            if (ix->xs) draw_stored(j, g, P, ix->xs + xb + c, i * W + cc);
            else if (face[cc] == fe) draw_texel(j, fc, g, P, i * W + cc, i, c);
        }
    }
}

/* Phase 2: every pair's segment drawn into its face's texels within rows r0..r1-1. */
static void *draw_band(void *arg) {
    raster_job *j = arg;
    const skv_surf_layout_index *ix = j->ix;
    int64_t W = ix->width, done = 0;
    double *cache = malloc(sizeof(double) * 4 * CACHE_TEXELS); /* NULL: no cache, the same result */
    for (int32_t o = 0; o < ix->norder; o++) {
        int32_t f = ix->order[o];
        if (j->pstart[f] == j->pstart[f + 1]) continue;
        const fmap *fm = &ix->f[f];
        int32_t i0 = fm->i0 > j->r0 ? fm->i0 : (int32_t)j->r0, i1 = fm->i1 < j->r1 - 1 ? fm->i1 : (int32_t)(j->r1 - 1);
        if (i0 > i1) continue;
        const double *P = face_corners(j->m, f);
        const int64_t *tl = fm->fit ? NULL : ix->tex + fm->list, tlo = j->r0 * W, thi = j->r1 * W;
        face_cache fc = {NULL, 0, 0, 0};
        if (cache && j->pstart[f + 1] - j->pstart[f] > 1) { /* the face's texels in the band, once */
            if (!fm->fit && fm->count <= CACHE_TEXELS) {
                fc = (face_cache){cache, 0, 0, 1};
                for (int32_t q2 = 0; q2 < fm->count; q2++)
                    if (tl[q2] >= tlo && tl[q2] < thi) texel_at(j->lay, P, tl[q2], cache + 4 * q2);
            } else if (fm->fit && !ix->xs && ((int64_t)fm->j1 - fm->j0 + 1) * (i1 - i0 + 1) <= CACHE_TEXELS) {
                fc = (face_cache){cache, i0, fm->j0, (int64_t)fm->j1 - fm->j0 + 1};
                for (int32_t i = i0; i <= i1; i++) {
                    const int32_t *sp = ix->span + 2 * (fm->span + i - fm->i0), *face = j->lay->face + i * W;
                    for (int32_t c = sp[0], fe = j->m->ext[f]; c <= sp[1]; c++) {
                        int32_t cc = c >= W ? c - (int32_t)W : c;
                        if (face[cc] == fe) texel_at(j->lay, P, i * W + cc, cache + 4 * ((i - i0) * fc.bw + (c - fc.j0)));
                    }
                }
            }
        }
        for (int64_t q = j->pstart[f]; q < j->pstart[f + 1]; q++, done++) {
            if ((done & 1023) == 0 && j->cancel && *j->cancel) { j->err = SKV_SURF_ECANCEL; free(cache); return NULL; }
            rseg seg;
            seg_at(j->r, j->sj[j->plist[q]], j->se[j->plist[q]], &seg);
            draw_pair(j, &fc, &seg, f, fm, P, i0, i1, tlo, thi);
        }
    }
    free(cache);
    return NULL;
}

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

/* Run fn on jobs[0] here and on jobs[1] on a second thread (when nt == 2). */
static void run_two(void *(*fn)(void *), raster_job *jobs, int nt) {
    pthread_t th;
    int started = nt == 2 && pthread_create(&th, NULL, fn, &jobs[1]) == 0;
    fn(&jobs[0]);
    if (started) pthread_join(th, NULL);
    else if (nt == 2) fn(&jobs[1]);
}

int skv_layout_reset(const skv_surf_layout *lay, float *height) {
    if (!lay || !layout_ok(lay) || (lay->n > 0 && !height)) return SKV_SURF_EINVAL;
    for (int64_t i = 0; i < lay->n; i++) height[i] = 1.0f;
    return SKV_SURF_OK;
}

/* The checks and set-up shared by the rasteriser and the drawer: the layout's index (lay's, or a new
 * one in *own) and, with reset, height all 1 (the drawer's thread does that itself, while the trace
 * starts). */
static int raster_setup(const skv_surf_mesh *m, const skv_surf_layout *lay, int32_t profile, volatile int *cancel,
                        float *height, int reset, const skv_surf_layout_index **ix, skv_surf_layout_index **own) {
    if (!m || !lay || !layout_ok(lay) || (lay->n > 0 && !height) || profile < 0 || profile > 2) return SKV_SURF_EINVAL;
    *ix = lay->index;
    *own = NULL;
    if (*ix) {
        int64_t W = lay->width > 0 ? lay->width : (lay->n > 0 ? lay->n : 1);
        if ((*ix)->m != m || (*ix)->nf != m->nf || (*ix)->n != lay->n || (*ix)->width != W) return SKV_SURF_EINVAL;
    }
    if (reset) for (int64_t i = 0; i < lay->n; i++) height[i] = 1.0f;
    if (!*ix) {
        int rc = skv_surf_layout_index_new(m, lay, SKV_SURF_POINT_STORE, cancel, own);
        if (rc != SKV_SURF_OK) return rc;
        *ix = *own;
    }
    return SKV_SURF_OK;
}

/* The first row of the second thread's band: the row that halves the drawing of the pairs (pstart:
 * each face's count), each face's share spread evenly over the rows of its texels. The segments of
 * one call are often in one part of the layout (the last furrows of a trace, drawn at its end, lie
 * near each other): half the layout's texels would leave one thread most of the work. */
static int64_t split_pairs(const skv_surf_layout_index *ix, const int64_t *pstart) {
    int64_t H = ix->height, best = H / 2;
    double *w = calloc((size_t)H + 1, sizeof(double)); /* per row, from its differences */
    if (!w) return best;
    double total = 0.0;
    for (int32_t f = 0; f < ix->nf; f++) {
        int64_t n = pstart[f + 1] - pstart[f];
        const fmap *fm = &ix->f[f];
        if (n <= 0 || !fm->count) continue;
        double per = (double)n / ((double)fm->i1 - fm->i0 + 1);
        w[fm->i0] += per;
        w[fm->i1 + 1] -= per;
        total += (double)n;
    }
    double run = 0.0, acc = 0.0;
    for (int64_t i = 0; i < H; i++) {
        run += w[i];
        if (2.0 * (acc + 0.5 * run) >= total) { best = i; break; } /* (half of row i to each side) */
        acc += run;
    }
    free(w);
    return best;
}

/* Draw the ns segments of r from point sj[k] to point se[k] into height (a minimum with what it holds),
 * on threads (1 or 2): each segment's faces found (the segments shared out), then the pairs by face,
 * each thread drawing its band of rows. r's faces are the caller's numbers with caller_faces, else
 * the mesh's. */
static int draw_segments(const skv_surf_mesh *m, const skv_surf_layout *lay, const skv_surf_layout_index *ix,
                         const skv_surf_records *r, int caller_faces, const int32_t *sj, const int32_t *se, int64_t ns,
                         int32_t profile, int threads, volatile int *cancel, float *height) {
    raster_job jobs[2];
    memset(jobs, 0, sizeof jobs);
    int64_t *pstart = NULL;
    int32_t *plist = NULL;
    int rc = SKV_SURF_OK;
    int nt = threads > 2 ? 2 : threads;
    if (ns < 1024) nt = 1; /* the work is per segment (and texel): not worth a thread for a few */
    for (int t = 0; t < nt; t++) {
        raster_job *jb = &jobs[t];
        jb->m = m; jb->lay = lay; jb->ix = ix; jb->r = r; jb->caller_faces = caller_faces; jb->sj = sj; jb->se = se;
        jb->s0 = ns * t / nt; jb->s1 = ns * (t + 1) / nt;
        jb->profile = profile; jb->cancel = cancel; jb->height = height;
    }
    run_two(hand_out, jobs, nt);
    for (int t = 0; t < nt; t++) if (jobs[t].err) rc = jobs[t].err;
    if (rc != SKV_SURF_OK) goto done;
    /* the pairs by face, so that each face's texels are drawn into one after another */
    pstart = calloc((size_t)m->nf + 1, sizeof(int64_t));
    int64_t npair = jobs[0].pairs.n + (nt == 2 ? jobs[1].pairs.n : 0);
    plist = skv_big_alloc(sizeof(int32_t) * (size_t)(npair ? npair : 1));
    if (!pstart || !plist) { rc = SKV_SURF_ENOMEM; goto done; }
    for (int t = 0; t < nt; t++)
        for (int64_t q = 0; q < jobs[t].pairs.n; q++) pstart[jobs[t].pairs.p[q].face + 1]++;
    for (int32_t f = 0; f < m->nf; f++) pstart[f + 1] += pstart[f];
    for (int t = 0; t < nt; t++) {
        for (int64_t q = 0; q < jobs[t].pairs.n; q++) plist[pstart[jobs[t].pairs.p[q].face]++] = jobs[t].pairs.p[q].seg;
        free(jobs[t].pairs.p);
        jobs[t].pairs.p = NULL;
    }
    for (int32_t f = m->nf; f > 0; f--) pstart[f] = pstart[f - 1];
    pstart[0] = 0;
    int64_t split = nt == 2 ? split_pairs(ix, pstart) : ix->height;
    for (int t = 0; t < nt; t++) {
        raster_job *jb = &jobs[t];
        jb->pstart = pstart;
        jb->plist = plist;
        jb->r0 = t == 1 ? split : 0;
        jb->r1 = nt == 2 && t == 0 ? split : ix->height;
    }
    run_two(draw_band, jobs, nt);
    for (int t = 0; t < nt; t++) if (jobs[t].err) rc = jobs[t].err;
done:
    free(jobs[0].pairs.p); free(jobs[1].pairs.p); free(pstart); free(plist);
    return rc;
}

int skv_surf_rasterize(const skv_surf_mesh *m, const skv_surf_records *r, const skv_surf_layout *lay,
                       int32_t profile, int threads, volatile int *cancel, float *height) {
    if (!r || threads < 1 || !valid_records(r) || r->n_points > INT32_MAX) return SKV_SURF_EINVAL;
    const skv_surf_layout_index *ix = NULL;
    skv_surf_layout_index *own = NULL;
    int rc = raster_setup(m, lay, profile, cancel, height, 1, &ix, &own);
    if (rc != SKV_SURF_OK) return rc;
    int64_t nseg = 0;
    for (int64_t k = 0; k < r->n_furrows; k++) nseg += r->start[k + 1] - r->start[k] > 0 ? r->start[k + 1] - r->start[k] - 1 : 0;
    size_t cap = (size_t)(nseg ? nseg : 1);
    int32_t *sj = skv_big_alloc(sizeof(int32_t) * 2 * cap), *se = sj ? sj + cap : NULL; /* merged: first, last point */
    if (!sj) { rc = SKV_SURF_ENOMEM; goto out; }
    int64_t ns = 0;
    for (int64_t k = 0; k < r->n_furrows; k++)
        for (int64_t j = r->start[k]; j + 1 < r->start[k + 1];) {
            if (!seg_ok(r, j)) { j++; continue; }
            int64_t e = merge_end(r->pos, r->width, r->depth, j, r->start[k + 1]);
            sj[ns] = (int32_t)j;
            se[ns++] = (int32_t)e;
            j = e;
        }
    rc = draw_segments(m, lay, ix, r, 1, sj, se, ns, profile, threads, cancel, height);
out:
    free(sj);
    skv_surf_layout_index_free(own);
    if (rc != SKV_SURF_OK) for (int64_t i = 0; i < lay->n; i++) height[i] = 1.0f;
    return rc;
}

/* -------------------------------------------------------------------- streaming drawer ----- */

/* Segments handed over by the tracer, in blocks that never move once allocated (the drawer reads
 * the published ones while the tracer fills the next). The drawer claims what has been published, up
 * to DBATCH at a time, and draws it as the rasteriser does, face by face in the drawing order (each
 * face's rows read once for all its segments of the batch, and the next face's beside them: in the
 * trace's order a face's rows are read again for each segment that reaches it, from the whole
 * layout, which cost about 1.4 times as much per segment). At the finish the rest is drawn as the
 * rasteriser draws: both threads find its segments' faces (half each), then each draws the pairs face
 * by face into its band of rows, so the trace's thread helps with the drawing it left. (A batch in
 * flight at the finish is drawn to its end first: DBATCH bounds that wait.) */
#define DBLOCK 4096
#define DBATCH 512
typedef struct dseg { double a[3], b[3], w, dep; int32_t fa, fb; } dseg;

struct skv_drawer {
    raster_job job;               /* m, lay, ix, profile, cancel, height */
    skv_surf_layout_index *own;   /* the index built for this call, if lay has none */
    pthread_mutex_t mu;
    pthread_cond_t cv;            /* the drawer waits for segments; the finisher for its chunk */
    dseg **blocks;                /* guarded by mu while segments are pushed (the tracer grows it) */
    int64_t nblock, cblock;
    int64_t avail;                /* segments published (mu) */
    int64_t next;                 /* first segment not claimed by the drawer (mu) */
    int64_t filled;               /* segments written (the tracer's; >= avail) */
    int handed;                   /* the drawer has stopped streaming and set split (mu) */
    int finished, abort;          /* no more segments; stop now (mu) */
    int64_t split;                /* from the finish on: the first segment left to draw (mu) */
    pthread_t th;
    int started;
    pair_list pairs;              /* the drawer's batch: (segment in the batch, face's rank in the drawing order) */
    pair_t *sorted;               /* room to sort them: csorted pairs */
    int64_t csorted;
};

/* The n pairs of p sorted by rank (their .face), stably, by 8-bit digits (tmp: n more; nrank: the
 * ranks' bound). Returns the sorted array (p or tmp). */
static pair_t *sort_by_rank(pair_t *p, pair_t *tmp, int64_t n, int32_t nrank) {
    int64_t cnt[257];
    pair_t *src = p, *dst = tmp;
    for (int shift = 0; shift == 0 || (shift < 32 && ((uint32_t)(nrank > 0 ? nrank - 1 : 0) >> shift)); shift += 8) {
        memset(cnt, 0, sizeof cnt);
        for (int64_t k = 0; k < n; k++) cnt[(((uint32_t)src[k].face >> shift) & 255) + 1]++;
        for (int b = 0; b < 256; b++) cnt[b + 1] += cnt[b];
        for (int64_t k = 0; k < n; k++) dst[cnt[((uint32_t)src[k].face >> shift) & 255]++] = src[k];
        pair_t *x = src; src = dst; dst = x;
    }
    return src;
}

/* Draw the n segments from s into every row (search state fs): their faces found, then the pairs
 * drawn face by face in the drawing order. 0, or -1 out of memory. */
static int draw_batch(skv_drawer *d, face_search *fs, const dseg *s, int64_t n) {
    raster_job *j = &d->job;
    const skv_surf_mesh *m = j->m;
    const skv_surf_layout_index *ix = j->ix;
    const face_cache nocache = {NULL, 0, 0, 0};
    pair_list *pl = &d->pairs;
    pl->n = 0;
    for (int64_t k = 0; k < n; k++) {
        const dseg *x = s + k;
        if (!seg_good(x->a, x->b, x->w, x->dep)) continue;
        rseg g;
        seg_make(x->a, x->b, x->w, x->dep, &g);
        int32_t nq = reach_faces(m, ix->fp, fs, &g, x->fa, x->fb);
        for (int32_t q = 0; q < nq; q++) {
            int32_t f = fs->queue[q];
            if (ix->fp[f] >= 0.0 && pair_push(pl, (int32_t)k, ix->rank[f])) return -1;
        }
    }
    if (pl->n == 0) return 0;
    if (d->csorted < pl->n) {
        free(d->sorted);
        d->sorted = malloc(sizeof(pair_t) * (size_t)pl->cap);
        d->csorted = d->sorted ? pl->cap : 0;
        if (!d->sorted) return -1;
    }
    const pair_t *q = sort_by_rank(pl->p, d->sorted, pl->n, ix->norder);
    for (int64_t k = 0; k < pl->n; k++) {
        const dseg *x = s + q[k].seg;
        int32_t f = ix->order[q[k].face];
        rseg g;
        seg_make(x->a, x->b, x->w, x->dep, &g);
        const fmap *fm = &ix->f[f];
        draw_pair(j, &nocache, &g, f, fm, face_corners(m, f), fm->i0, fm->i1, 0, ix->n);
    }
    return 0;
}

/* Segments split .. filled-1 (the pushing and the streaming are over), drawn by draw_segments on two
 * threads: copied into records of two points each (the segment's start and end). */
static int draw_rest(skv_drawer *d) {
    int64_t n = d->filled - d->split;
    if (n <= 0) return SKV_SURF_OK;
    if (n > INT32_MAX / 2) return SKV_SURF_ENOMEM;
    size_t n2 = 2 * (size_t)n;
    double *pos = skv_big_alloc(sizeof(double) * 5 * n2); /* 2 n points: 3 coordinates, then widths, depths */
    int32_t *face = malloc(sizeof(int32_t) * 2 * n2);     /* 2 n faces, then the n firsts and n lasts */
    if (!pos || !face) { free(pos); free(face); return SKV_SURF_ENOMEM; }
    double *width = pos + 3 * n2, *depth = width + n2;
    int32_t *sj = face + n2, *se = sj + n;
    for (int64_t k = 0; k < n; k++) {
        int64_t g = d->split + k;
        const dseg *x = d->blocks[g / DBLOCK] + g % DBLOCK;
        memcpy(pos + 6 * k, x->a, sizeof x->a);
        memcpy(pos + 6 * k + 3, x->b, sizeof x->b);
        width[2 * k] = width[2 * k + 1] = x->w;
        depth[2 * k] = depth[2 * k + 1] = x->dep;
        face[2 * k] = x->fa;
        face[2 * k + 1] = x->fb;
        sj[k] = (int32_t)(2 * k);
        se[k] = (int32_t)(2 * k + 1);
    }
    skv_surf_records r = {n, (int64_t)n2, NULL, face, pos, width, depth};
    raster_job *j = &d->job;
    int rc = draw_segments(j->m, j->lay, j->ix, &r, 0, sj, se, n, j->profile, 2, j->cancel, j->height);
    free(pos);
    free(face);
    return rc;
}

/* Draw the published segments as they come, chunk by chunk; from the finish on, the rest in the
 * first band of rows. */
static void *drawer_main(void *arg) {
    skv_drawer *d = arg;
    raster_job *j = &d->job;
    for (int64_t i = 0; i < j->lay->n; i++) j->height[i] = 1.0f; /* (the tracer does not touch it) */
    face_search fs;
    int ok = face_search_init(&fs, j->m->nf) == SKV_SURF_OK;
    pthread_mutex_lock(&d->mu);
    if (!ok) j->err = SKV_SURF_ENOMEM;
    while (ok && !j->err) {
        while (d->next == d->avail && !d->finished && !d->abort) pthread_cond_wait(&d->cv, &d->mu);
        if (d->finished || d->abort) break;
        int64_t c0 = d->next, c1 = c0 + DBLOCK - c0 % DBLOCK; /* (a batch stays within its block) */
        if (c1 > c0 + DBATCH) c1 = c0 + DBATCH;
        if (c1 > d->avail) c1 = d->avail;
        d->next = c1;
        const dseg *blk = d->blocks[c0 / DBLOCK];
        pthread_mutex_unlock(&d->mu);
        if (j->cancel && *j->cancel) j->err = SKV_SURF_ECANCEL;
        else if (draw_batch(d, &fs, blk + c0 % DBLOCK, c1 - c0)) j->err = SKV_SURF_ENOMEM;
        pthread_mutex_lock(&d->mu);
    }
    d->split = d->next; /* nothing in flight: the rest from here is drawn at the finish */
    d->handed = 1;
    pthread_cond_broadcast(&d->cv);
    pthread_mutex_unlock(&d->mu);
    if (ok) face_search_free(&fs);
    return NULL;
}

int skv_drawer_start(const skv_surf_mesh *m, const skv_surf_layout *lay, int32_t profile, volatile int *cancel,
                     float *height, skv_drawer **out) {
    if (!out) return SKV_SURF_EINVAL;
    *out = NULL;
    skv_drawer *d = calloc(1, sizeof *d);
    if (!d) return SKV_SURF_ENOMEM;
    const skv_surf_layout_index *ix = NULL;
    int rc = raster_setup(m, lay, profile, cancel, height, 0, &ix, &d->own);
    if (rc != SKV_SURF_OK) { skv_layout_reset(lay, height); free(d); return rc; }
    raster_job *j = &d->job;
    j->m = m; j->lay = lay; j->ix = ix; j->profile = profile; j->cancel = cancel; j->height = height;
    j->r0 = 0; j->r1 = ix->height;
    if (pthread_mutex_init(&d->mu, NULL) != 0) {
        skv_layout_reset(lay, height); skv_surf_layout_index_free(d->own); free(d);
        return SKV_SURF_ENOMEM;
    }
    if (pthread_cond_init(&d->cv, NULL) != 0) {
        pthread_mutex_destroy(&d->mu); skv_layout_reset(lay, height); skv_surf_layout_index_free(d->own); free(d);
        return SKV_SURF_ENOMEM;
    }
    d->started = pthread_create(&d->th, NULL, drawer_main, d) == 0; /* else: all drawn at the finish */
    *out = d;
    return SKV_SURF_OK;
}

int skv_drawer_push(skv_drawer *d, int64_t npts, const double *pos, const double *width, const double *depth,
                    const int32_t *face) {
    for (int64_t k = 0, e; k + 1 < npts; k = e) { /* the merged segments, as the rasteriser's */
        if (!seg_good(pos + 3 * k, pos + 3 * (k + 1), width[k], depth[k])) { e = k + 1; continue; }
        e = merge_end(pos, width, depth, k, npts);
        int64_t slot = d->filled % DBLOCK;
        if (slot == 0) { /* a new block */
            dseg *blk = malloc(sizeof(dseg) * DBLOCK);
            if (!blk) return -1;
            pthread_mutex_lock(&d->mu);
            if (d->nblock == d->cblock) {
                int64_t c = d->cblock ? 2 * d->cblock : 64;
                dseg **nb = realloc(d->blocks, sizeof(dseg *) * (size_t)c);
                if (!nb) { pthread_mutex_unlock(&d->mu); free(blk); return -1; }
                d->blocks = nb;
                d->cblock = c;
            }
            d->blocks[d->nblock++] = blk;
            pthread_mutex_unlock(&d->mu);
        }
        dseg *s = &d->blocks[d->filled / DBLOCK][slot]; /* (only this thread changes the array) */
        memcpy(s->a, pos + 3 * k, sizeof s->a);
        memcpy(s->b, pos + 3 * e, sizeof s->b);
        s->w = width[k];
        s->dep = depth[k];
        s->fa = face[k];
        s->fb = face[e];
        d->filled++;
    }
    pthread_mutex_lock(&d->mu);
    d->avail = d->filled;
    pthread_cond_signal(&d->cv);
    pthread_mutex_unlock(&d->mu);
    return 0;
}

int skv_drawer_finish(skv_drawer *d, int abort) {
    if (!d) return SKV_SURF_EINVAL;
    int rc = SKV_SURF_OK;
    pthread_mutex_lock(&d->mu);
    d->finished = 1;
    d->abort = abort != 0;
    d->avail = d->filled;
    pthread_cond_broadcast(&d->cv);
    while (d->started && !d->handed) pthread_cond_wait(&d->cv, &d->mu); /* its chunk done: the rest is shared */
    pthread_mutex_unlock(&d->mu);
    if (d->started) pthread_join(d->th, NULL);
    else for (int64_t i = 0; i < d->job.lay->n; i++) d->job.height[i] = 1.0f; /* (no thread: all drawn here) */
    if (!abort && d->job.err == SKV_SURF_OK) rc = draw_rest(d);
    if (rc == SKV_SURF_OK) rc = abort ? SKV_SURF_ECANCEL : d->job.err;
    if (rc != SKV_SURF_OK) for (int64_t i = 0; i < d->job.lay->n; i++) d->job.height[i] = 1.0f;
    for (int64_t b = 0; b < d->nblock; b++) free(d->blocks[b]);
    free(d->blocks);
    free(d->pairs.p);
    free(d->sorted);
    pthread_cond_destroy(&d->cv);
    pthread_mutex_destroy(&d->mu);
    skv_surf_layout_index_free(d->own);
    free(d);
    return rc;
}

int skv_surf_layout_bary(int32_t nuv, const double *uv, int32_t nf, const int32_t *faces, int32_t width,
                         int32_t height, int32_t periodic, const int32_t *faceid, float *out, volatile int *cancel) {
    if (nuv < 0 || nf < 0 || width < 1 || height < 1 || width > 65536 || height > 65536) return SKV_SURF_EINVAL;
    if ((nuv > 0 && !uv) || (nf > 0 && !faces) || !faceid || !out) return SKV_SURF_EINVAL;
    for (int32_t i = 0; i < height; i++) {
        if ((i & 63) == 0 && cancel && *cancel) return SKV_SURF_ECANCEL;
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
    }
    return SKV_SURF_OK;
}

/* skinviz furrow rasterizer: the C core. It knows nothing of Python (see furrows.h).
 *
 * Point location: every valid face gets its barycentric map (relative to its first vertex) and
 * bounding box; a uniform grid of cells (about one face per cell) lists, per cell, the faces whose
 * box meets it in DESCENDING index order, so the first face found to contain a point is the
 * painter's-order winner. The face-id image rasterizes faces in ascending order with the very same
 * containment predicate, so both agree exactly at pixel centres.
 *
 * Furrows (sec. 3.3): per segment, the direction is interpolated barycentrically at P, rotated by a
 * random angle of size f_angle, and followed for f_length. The segment is walked cell by cell
 * (Amanatides-Woo, every pixel the segment passes through): the first pixel whose centre line
 * belongs to another furrow of this field ends it (Q = middle of the segment's span inside that
 * pixel); the first point outside every triangle (or the image) ends it at the border (Q found by
 * bisection to 1/1024 of the step). Then B is set on the pixel centres within f_density/2 of PQ
 * and on the centre-line pixels, the centre-line pixels get the furrow's id, and PQ is drawn as a
 * capsule of width f_width and depth f_depth, box-filtered across its width (anti-aliased), into
 * the pixels inside the mesh, by taking the minimum.
 */
#if !defined(_WIN32) && !defined(_POSIX_C_SOURCE)
#define _POSIX_C_SOURCE 200809L
#endif
#include "furrows.h"

#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#if !defined(_WIN32)
#include <pthread.h>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#define SKV_HAVE_THREADS 1
#else
#define SKV_HAVE_THREADS 0
#endif

int skv_abi_version(void) { return SKV_ABI_VERSION; }

/* ------------------------------------------------------------------ two-way parallelism ---- */
/* Work is split in two independent halves (the two fields; two bands of rows); each half
 * writes only its own outputs, so results do not depend on the thread count. */
typedef void (*task_fn)(void *);
struct tramp { task_fn fn; void *arg; };
#if SKV_HAVE_THREADS
static void *tramp_run(void *p) {
    struct tramp *t = (struct tramp *)p;
    t->fn(t->arg);
    return NULL;
}
#endif

static void run_pair(task_fn fn, void *a, void *b, int threads) {
#if SKV_HAVE_THREADS
    if (threads > 1 && b) {
        pthread_t th;
        struct tramp t = {fn, b};
        if (pthread_create(&th, NULL, tramp_run, &t) == 0) {
            fn(a);
            pthread_join(th, NULL);
            return;
        }
    }
#else
    (void)threads;
#endif
    fn(a);
    if (b) fn(b);
}

#define BARY_EPS 1e-9
/* floor/ceil without a libm call (baseline x86-64 has no SSE4.1 round instruction). */
static inline double ffloor(double x) {
    if (!(fabs(x) < 4e18)) return floor(x);
    double t = (double)(int64_t)x;
    return t > x ? t - 1.0 : t;
}
static inline double fceil(double x) {
    if (!(fabs(x) < 4e18)) return ceil(x);
    double t = (double)(int64_t)x;
    return t < x ? t + 1.0 : t;
}
/* The same for values known to be finite and far below 2^53 (grid coordinates). */
static inline double bfloor(double x) { double t = (double)(int64_t)x; return t > x ? t - 1.0 : t; }
static inline double bceil(double x) { double t = (double)(int64_t)x; return t < x ? t + 1.0 : t; }
#define MIN2(a, b) ((a) < (b) ? (a) : (b))
#define MAX2(a, b) ((a) > (b) ? (a) : (b))

static inline int64_t wrap_i(int64_t x, int64_t W) {
    int64_t m = x % W;
    return m < 0 ? m + W : m;
}
#define COORD_MAX 1e9
#define MAX_GRID_ENTRIES ((int64_t)1 << 26)

/* ------------------------------------------------------------------ random numbers ---- */

static inline uint64_t mix64(uint64_t z) {
    z = (z ^ (z >> 30)) * UINT64_C(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94D049BB133111EB);
    return z ^ (z >> 31);
}

/* splitmix64 stream */
static inline uint64_t rng_next(uint64_t *state) {
    *state += UINT64_C(0x9E3779B97F4A7C15);
    return mix64(*state);
}

static inline double rng_uniform(uint64_t *state) { /* [0, 1) */
    return (double)(rng_next(state) >> 11) * (1.0 / 9007199254740992.0);
}

/* Bijection of [0, n) (Feistel network on 2h bits, cycle walking). */
typedef struct { uint64_t n, mask; int h; uint64_t key[4]; } perm_t;

static void perm_init(perm_t *p, uint64_t n, uint64_t seed) {
    int bits = 1;
    while (bits < 62 && (UINT64_C(1) << bits) < n) bits++;
    p->h = (bits + 1) / 2;
    p->mask = (UINT64_C(1) << p->h) - 1;
    p->n = n;
    uint64_t st = seed ^ UINT64_C(0x5851F42D4C957F2D);
    for (int r = 0; r < 4; r++) p->key[r] = rng_next(&st);
}

static uint64_t perm_apply(const perm_t *p, uint64_t i) {
    uint64_t x = i;
    do {
        uint64_t l = x >> p->h, r = x & p->mask;
        for (int k = 0; k < 4; k++) {
            uint64_t nl = r;
            r = l ^ (mix64(r ^ p->key[k]) & p->mask);
            l = nl;
        }
        x = (l << p->h) | r;
    } while (x >= p->n);
    return x;
}

/* ------------------------------------------------------------------ point location ---- */

typedef struct {
    double as, at;          /* first vertex */
    double e0, e1, e2, e3;  /* (b1, b2) = E (s - as, t - at) */
    double smin, smax, tmin, tmax;
    int valid;
} face_geom;

/* A grid entry (8 bytes): the face and a conservative box, within its cell, of the points the face
 * can contain there, quantized to 1/128 of the cell (a cheap first rejection, see cell_entry):
 * q = (s0, t0, 127 - s1, 127 - t1) byte-wise, so that a point with quantized coordinates (a, b)
 * passes iff every byte of (a, b, 127 - a, 127 - b) is >= that of q (one SWAR test). */
struct cell_ent { uint32_t q; int32_t f; };
#define QBITS 7
#define QMAX ((1 << QBITS) - 1)

/* A face's centroid as a seed point ((s, t) wrapped into [0, W) when periodic) and its pixel index
 * (-1: invalid face, or the centroid is outside the image). */
struct seed_pt { double ps, pt; int64_t pix; };

/* The part of a face's geometry that point location reads first, in one 64-byte line: the
 * barycentric map and the face's exact box rounded INWARDS to float. A point inside that float box is
 * inside the exact box; only one outside it (near or beyond the box's border) reads the exact box
 * from face_geom, so hot_contains decides exactly as face_contains does. An invalid face gets an
 * empty float box (and is then refused by face_contains). */
typedef struct {
    double as, at, e0, e1, e2, e3;
    float smin, smax, tmin, tmax;
} face_hot;

typedef struct {
    const skv_mesh *m;
    face_geom *fg;
    face_hot *fh;      /* 64-byte aligned, inside fh_mem */
    void *fh_mem;
    struct seed_pt *cen; /* per face: its centroid seed (steps 2/6), pix -1 if none */
    int32_t gw, gh;
    double inv_g, gsize;
    int32_t *cell_start; /* gw*gh + 1 */
    struct cell_ent *cell_faces;
} locator;

static void face_geom_build(const skv_mesh *m, int32_t f, face_geom *g) {
    memset(g, 0, sizeof *g);
    const int32_t *fv = m->faces + 3 * (size_t)f;
    double s[3], t[3];
    for (int k = 0; k < 3; k++) {
        int32_t v = fv[k];
        if (v < 0 || v >= m->nv) return;
        s[k] = m->uv[2 * (size_t)v];
        t[k] = m->uv[2 * (size_t)v + 1];
        if (!isfinite(s[k]) || !isfinite(t[k]) || fabs(s[k]) > COORD_MAX || fabs(t[k]) > COORD_MAX) return;
    }
    double bs = s[1] - s[0], bt = t[1] - t[0], cs = s[2] - s[0], ct = t[2] - t[0];
    double det = bs * ct - cs * bt;
    double ext = fmax(fmax(fabs(bs), fabs(cs)), fmax(fabs(bt), fabs(ct)));
    if (!(ext > 0.0) || !(fabs(det) > 1e-13 * ext * ext) || !(fabs(det) > 1e-200)) return;
    double id = 1.0 / det;
    g->as = s[0]; g->at = t[0];
    g->e0 = ct * id;  g->e1 = -cs * id;
    g->e2 = -bt * id; g->e3 = bs * id;
    if (!isfinite(g->e0) || !isfinite(g->e1) || !isfinite(g->e2) || !isfinite(g->e3)) return;
    g->smin = fmin(s[0], fmin(s[1], s[2])); g->smax = fmax(s[0], fmax(s[1], s[2]));
    g->tmin = fmin(t[0], fmin(t[1], t[2])); g->tmax = fmax(t[0], fmax(t[1], t[2]));
    g->valid = 1;
}

static inline int bary_at(const face_geom *g, double s, double t, double *b1, double *b2) {
    double ds = s - g->as, dt = t - g->at;
    double u = g->e0 * ds + g->e1 * dt, v = g->e2 * ds + g->e3 * dt;
    if (u >= -BARY_EPS && v >= -BARY_EPS && u + v <= 1.0 + BARY_EPS) {
        *b1 = u; *b2 = v;
        return 1;
    }
    return 0;
}

/* Whether face g contains (s, t); s is wrapped into [0, W) when periodic and the face is tried at
 * s + kW for every k that puts the point in its box. */
static inline int face_contains(const face_geom *g, int periodic, double W, double s, double t,
                                double *b1, double *b2) {
    if (!g->valid || t < g->tmin || t > g->tmax) return 0;
    if (!periodic) {
        if (s < g->smin || s > g->smax) return 0;
        return bary_at(g, s, t, b1, b2);
    }
    double k0 = fceil((g->smin - s) / W), k1 = ffloor((g->smax - s) / W);
    if (k1 - k0 > 3) k1 = k0 + 3;
    for (double k = k0; k <= k1; k += 1.0) {
        if (bary_at(g, s + k * W, t, b1, b2)) return 1;
    }
    return 0;
}

static inline int32_t cell_of(double x, double inv_g, int32_t n) {
    double c = bfloor(x * inv_g); /* |x| <= COORD_MAX or inside the grid */
    if (c < 0) return 0;
    if (c >= n) return n - 1;
    return (int32_t)c;
}

/* Position of x within cell c of its axis, in 1/128 of a cell, clamped to [0, QMAX]. A monotone
 * (non-decreasing) function of x for a fixed c: every step (product by a positive constant,
 * subtraction of a constant, exact scaling, truncation of a non-negative value, clamping) is.
 * So lo <= x <= hi implies qpos(lo) <= qpos(x) <= qpos(hi), whatever the rounding: a box of
 * real bounds quantized with it never rejects a point inside it. x finite or +-Inf; NaN -> 0. */
static inline uint32_t qpos(double x, double inv_g, int32_t c) {
    double p = (x * inv_g - (double)c) * (double)(1 << QBITS);
    if (!(p >= 0.0)) return 0;
    if (p >= (double)QMAX) return QMAX;
    return (uint32_t)p;
}
static inline uint32_t qpoint(uint32_t a, uint32_t b) {
    return a | (b << 8) | ((uint32_t)(QMAX - a) << 16) | ((uint32_t)(QMAX - b) << 24);
}
/* every byte of the point's code >= the entry's (bytes are <= 127: no borrow between bytes) */
static inline int qpass(uint32_t point, uint32_t ent) {
    return (((point | 0x80808080u) - ent) & 0x80808080u) == 0x80808080u;
}

/* Column pieces of a face's s-range, in wrapped coordinates [0, W) when periodic: up to 2. Returns
 * the number of pieces; (-1) means "all columns". */
static int s_pieces(const face_geom *g, int periodic, double W, double lo[2], double hi[2]) {
    if (!periodic) {
        if (g->smax < 0 || g->smin > W) return 0;
        lo[0] = fmax(g->smin, 0.0); hi[0] = fmin(g->smax, W);
        return 1;
    }
    double k0 = ffloor(g->smin / W), k1 = ffloor(g->smax / W);
    if (k1 - k0 >= 2 || g->smax - g->smin >= W - 2.0) return -1;
    if (k1 == k0) {
        lo[0] = g->smin - k0 * W; hi[0] = g->smax - k0 * W;
        return 1;
    }
    lo[0] = g->smin - k0 * W; hi[0] = W;
    lo[1] = 0.0; hi[1] = g->smax - k1 * W;
    return 2;
}

static inline float f_in_lo(double x) { /* smallest float >= x (x finite, |x| <= COORD_MAX) */
    float v = (float)x;
    if ((double)v < x) v = nextafterf(v, INFINITY);
    return v;
}
static inline float f_in_hi(double x) { /* largest float <= x */
    float v = (float)x;
    if ((double)v > x) v = nextafterf(v, -INFINITY);
    return v;
}

static void face_hot_build(const face_geom *g, face_hot *h) {
    memset(h, 0, sizeof *h);
    if (!g->valid) { h->smin = h->tmin = INFINITY; h->smax = h->tmax = -INFINITY; return; }
    h->as = g->as; h->at = g->at; h->e0 = g->e0; h->e1 = g->e1; h->e2 = g->e2; h->e3 = g->e3;
    h->smin = f_in_lo(g->smin); h->smax = f_in_hi(g->smax);
    h->tmin = f_in_lo(g->tmin); h->tmax = f_in_hi(g->tmax);
}

/* face_contains(&fg[f], ...) for a face index f in [0, nf), reading fh[f] only, unless the point
 * passes the barycentric test (on the very same numbers) but is not inside the inner float box:
 * the two tests of face_contains in the other order, with the same result. */
static inline int hot_contains(const face_hot *fh, const face_geom *fg, int32_t f, int periodic, double W, double s,
                               double t, double *b1, double *b2) {
    if (periodic) return face_contains(&fg[f], periodic, W, s, t, b1, b2);
    const face_hot *h = &fh[f];
    double ds = s - h->as, dt = t - h->at;
    double u = h->e0 * ds + h->e1 * dt, v = h->e2 * ds + h->e3 * dt;
    if (!(u >= -BARY_EPS && v >= -BARY_EPS && u + v <= 1.0 + BARY_EPS)) return 0;
    if (!(s >= h->smin && s <= h->smax && t >= h->tmin && t <= h->tmax)) {
        const face_geom *g = &fg[f];
        if (!g->valid || t < g->tmin || t > g->tmax || s < g->smin || s > g->smax) return 0;
    }
    *b1 = u; *b2 = v;
    return 1;
}

static void locator_free(locator *L) {
    free(L->fg); free(L->fh_mem); free(L->cen); free(L->cell_start); free(L->cell_faces);
    memset(L, 0, sizeof *L);
}

/* Sutherland-Hodgman: the part of polygon (xi, yi, n) where sg (coordinate axis - c) >= 0. */
static int clip_half(const double *xi, const double *yi, int n, double *xo, double *yo, int axis, double c,
                     double sg) {
    int m = 0;
    for (int k = 0; k < n; k++) {
        int l = k + 1 < n ? k + 1 : 0;
        double va = sg * ((axis ? yi[k] : xi[k]) - c), vb = sg * ((axis ? yi[l] : xi[l]) - c);
        if (va >= 0) { xo[m] = xi[k]; yo[m] = yi[k]; m++; }
        if ((va >= 0) != (vb >= 0)) {
            double u = va / (va - vb);
            xo[m] = axis ? xi[k] + u * (xi[l] - xi[k]) : c;
            yo[m] = axis ? c : yi[k] + u * (yi[l] - yi[k]);
            m++;
        }
    }
    return m;
}

/* Quantized entry box (see struct cell_ent) of the real box [slo, shi] x [tlo, thi] in cell
 * (cx, cy); periodic: the whole s-range of the cell. 0 when empty. */
static inline int ent_code(const locator *L, int periodic, double slo, double shi, double tlo, double thi,
                           int32_t cx, int32_t cy, uint32_t *q) {
    uint32_t s0 = 0, s1 = QMAX, t0 = qpos(tlo, L->inv_g, cy), t1 = qpos(thi, L->inv_g, cy);
    if (!periodic) { s0 = qpos(slo, L->inv_g, cx); s1 = qpos(shi, L->inv_g, cx); }
    if (s0 > s1 || t0 > t1) return 0;
    *q = s0 | (t0 << 8) | ((uint32_t)(QMAX - s1) << 16) | ((uint32_t)(QMAX - t1) << 24);
    return 1;
}

/* Entries recorded while counting (one clipping pass instead of two): per entry its cell and code,
 * in ascending face order; fstart[f] is where face f's entries begin. Bounded by TMP_MAX_ENTRIES:
 * past it (failed) the remaining faces are only counted and the grid is filled by a second pass. */
#ifndef TMP_MAX_ENTRIES
#define TMP_MAX_ENTRIES ((size_t)1 << 23)
#endif
struct tmp_ent { int32_t cell; uint32_t q; };
struct grid_tmp {
    struct tmp_ent *e;
    size_t n, cap;
    int32_t *fstart; /* nf + 1 */
    int failed;
};

static int tmp_reserve(struct grid_tmp *t, uint64_t more) {
    if (t->n + more <= t->cap) return 1;
    if (more > TMP_MAX_ENTRIES || t->n + more > TMP_MAX_ENTRIES) return 0;
    size_t cap = t->cap ? 2 * t->cap : 4096;
    if (cap < t->n + more) cap = t->n + (size_t)more;
    if (cap > TMP_MAX_ENTRIES) cap = TMP_MAX_ENTRIES;
    struct tmp_ent *e = (struct tmp_ent *)realloc(t->e, cap * sizeof *e);
    if (!e) return 0;
    t->e = e; t->cap = cap;
    return 1;
}

enum { GRID_COUNT = 0, GRID_FILL = 1, GRID_RECORD = 2 };

static inline void grid_put(locator *L, int mode, int32_t *fillpos, struct grid_tmp *tmp, size_t cell, int32_t f,
                            uint32_t q) {
    if (mode == GRID_FILL) {
        struct cell_ent *e = &L->cell_faces[fillpos[cell]++];
        e->f = f;
        e->q = q;
        return;
    }
    L->cell_start[cell + 1]++;
    if (mode == GRID_RECORD) {
        struct tmp_ent *t = &tmp->e[tmp->n++];
        t->cell = (int32_t)cell;
        t->q = q;
    }
}

/* Visit the cells of face f and give each cell whose entry is not empty that entry. The entry of
 * face g in cell (cx, cy) must hold every point p of the cell that face_contains accepts. Such p is
 * in the face's exact box, and (barycentrics >= -BARY_EPS, plus rounding) within eps <= 3e-9 ext +
 * 2^-48 (|coordinates| + ext) of a point p' of the triangle; p' is then in the cell's rectangle
 * expanded by eps, so p is in the box of (triangle clipped to the rectangle expanded by delta),
 * expanded by delta, for any delta > eps: delta below is far larger, and the rectangle is widened by
 * the rounding of cell_of too. The triangle is clipped to a column's strip once, and that polygon
 * to each row's strip (the same operations, in the same order, as clipping it to each cell).
 * (Periodic meshes: faces are tested at s + kW, so only t is bounded; so are faces far larger than
 * the grid.) Cell columns of periodic faces are expanded by one to be safe at boundaries. mode
 * GRID_COUNT: count, GRID_FILL: fill, GRID_RECORD: count and record into tmp (GRID_COUNT, and
 * tmp->failed set, when tmp cannot hold the face's cells). */
static int64_t grid_face(locator *L, int32_t f, int mode, int32_t *fillpos, struct grid_tmp *tmp) {
    const skv_mesh *m = L->m;
    const face_geom *g = &L->fg[f];
    double W = m->width, H = m->height;
    int64_t added = 0;
    if (!g->valid || g->tmax < 0 || g->tmin > H) return 0;
    double vs[3], vt[3];
    for (int k = 0; k < 3; k++) { /* valid: indices in range */
        int32_t v = m->faces[3 * (size_t)f + k];
        vs[k] = m->uv[2 * (size_t)v]; vt[k] = m->uv[2 * (size_t)v + 1];
    }
    int32_t cy0 = cell_of(g->tmin, L->inv_g, L->gh), cy1 = cell_of(g->tmax, L->inv_g, L->gh);
    double lo[2], hi[2];
    int np = s_pieces(g, m->periodic, W, lo, hi);
    if (np == 0) return 0;
    int32_t cols[2][2];
    int ncol = 0;
    if (np < 0) {
        cols[0][0] = 0; cols[0][1] = L->gw - 1; ncol = 1;
    } else {
        for (int p = 0; p < np; p++) {
            /* cell_of is monotone, so the exact range suffices without wrapping; the wrapped
             * pieces of a periodic face are rounded differently from the shifted point tests,
             * hence one more column on each side there */
            int32_t a = cell_of(lo[p], L->inv_g, L->gw), b = cell_of(hi[p], L->inv_g, L->gw);
            if (m->periodic) { a -= 1; b += 1; }
            cols[ncol][0] = a; cols[ncol][1] = b; ncol++;
        }
        /* merge/limit wrapped ranges so no cell is listed twice */
        int64_t total = 0;
        for (int p = 0; p < ncol; p++) total += (int64_t)cols[p][1] - cols[p][0] + 1;
        if (m->periodic && total >= L->gw) { cols[0][0] = 0; cols[0][1] = L->gw - 1; ncol = 1; }
    }
    if (mode == GRID_RECORD) {
        uint64_t ncells = 0;
        for (int p = 0; p < ncol; p++) ncells += (uint64_t)((int64_t)cols[p][1] - cols[p][0] + 1);
        ncells *= (uint64_t)((int64_t)cy1 - cy0 + 1);
        if (!tmp_reserve(tmp, ncells)) { tmp->failed = 1; mode = GRID_COUNT; }
    }
    double ext = MAX2(g->smax - g->smin, g->tmax - g->tmin);
    if (!m->periodic && ext <= 4.0 * (W + H)) {
        /* not periodic: one column range, inside [0, gw) */
        double dr = 1e-9 * (1.0 + W + H);
        double delta = 1e-6 + 1e-8 * ext + 1e-12 * (fabs(g->smin) + fabs(g->smax) + fabs(g->tmin) + fabs(g->tmax));
        double grow = dr + delta;
        for (int32_t cx = cols[0][0]; cx <= cols[0][1]; cx++) {
            double x0 = cx * L->gsize, x1 = (cx + 1) * L->gsize;
            if (cx == L->gw - 1) x1 = MAX2(x1, W);
            x0 -= grow; x1 += grow;
            /* A clip that keeps every vertex (none strictly outside its line) returns the polygon
             * unchanged, so it is skipped. The vertices the first clip of a pair adds lie on its
             * line, inside the second's (x0 < x1, y0 < y1): the second is tested on the bounds of
             * the vertices before the first. */
            double ax[16], ay[16], bx[16], by[16], px[16], py[16], qx[16], qy[16];
            const double *cxv = vs, *cyv = vt;
            int nc = 3;
            if (!(g->smin >= x0)) { nc = clip_half(cxv, cyv, nc, bx, by, 0, x0, 1.0); cxv = bx; cyv = by; }
            if (!(g->smax <= x1)) { nc = clip_half(cxv, cyv, nc, px, py, 0, x1, -1.0); cxv = px; cyv = py; }
            if (nc == 0) continue;
            double cyl = INFINITY, cyh = -INFINITY;
            for (int k = 0; k < nc; k++) { cyl = MIN2(cyl, cyv[k]); cyh = MAX2(cyh, cyv[k]); }
            for (int32_t cy = cy0; cy <= cy1; cy++) {
                double y0 = cy * L->gsize, y1 = (cy + 1) * L->gsize;
                if (cy == L->gh - 1) y1 = MAX2(y1, H);
                y0 -= grow; y1 += grow;
                /* every vertex below y0 or above y1 (> y0): clipping leaves nothing */
                if (cyh < y0 || cyl > y1) continue;
                const double *rx = cxv, *ry = cyv;
                int n = nc;
                if (!(cyl >= y0)) { n = clip_half(rx, ry, n, ax, ay, 1, y0, 1.0); rx = ax; ry = ay; }
                if (!(cyh <= y1)) { n = clip_half(rx, ry, n, qx, qy, 1, y1, -1.0); rx = qx; ry = qy; }
                if (n == 0) continue;
                double pxl = INFINITY, pxh = -INFINITY, pyl = INFINITY, pyh = -INFINITY;
                for (int k = 0; k < n; k++) {
                    pxl = MIN2(pxl, rx[k]); pxh = MAX2(pxh, rx[k]);
                    pyl = MIN2(pyl, ry[k]); pyh = MAX2(pyh, ry[k]);
                }
                double slo = MAX2(g->smin, pxl - delta), shi = MIN2(g->smax, pxh + delta);
                double tlo = MAX2(g->tmin, pyl - delta), thi = MIN2(g->tmax, pyh + delta);
                if (!(slo <= shi) || !(tlo <= thi)) continue;
                uint32_t q;
                if (!ent_code(L, 0, slo, shi, tlo, thi, cx, cy, &q)) continue;
                grid_put(L, mode, fillpos, tmp, (size_t)cy * L->gw + cx, f, q);
                added++;
            }
        }
        return added;
    }
    for (int32_t cy = cy0; cy <= cy1; cy++) {
        for (int p = 0; p < ncol; p++) {
            for (int32_t c = cols[p][0]; c <= cols[p][1]; c++) {
                int32_t cx = c;
                if (cx < 0) cx += L->gw;
                if (cx >= L->gw) cx -= L->gw;
                uint32_t q;
                if (!ent_code(L, m->periodic, g->smin, g->smax, g->tmin, g->tmax, cx, cy, &q)) continue;
                grid_put(L, mode, fillpos, tmp, (size_t)cy * L->gw + cx, f, q);
                added++;
            }
        }
    }
    return added;
}

static void centroid_seed(const skv_mesh *m, const face_geom *g, int32_t f, struct seed_pt *c) {
    c->ps = c->pt = 0.0;
    c->pix = -1;
    if (!g->valid) return;
    const int32_t *fv = m->faces + 3 * (size_t)f;
    double W = m->width;
    double ps = (m->uv[2 * (size_t)fv[0]] + m->uv[2 * (size_t)fv[1]] + m->uv[2 * (size_t)fv[2]]) / 3.0;
    double pt = (m->uv[2 * (size_t)fv[0] + 1] + m->uv[2 * (size_t)fv[1] + 1] + m->uv[2 * (size_t)fv[2] + 1]) / 3.0;
    if (m->periodic) { ps -= W * ffloor(ps / W); if (ps >= W || ps < 0) ps = 0; }
    /* |ps|, |pt| <= COORD_MAX (a valid face): the casts are in range */
    int64_t cx = (int64_t)ffloor(ps), cy = (int64_t)ffloor(pt);
    if (cy < 0 || cy >= m->height) return;
    if (m->periodic) { cx %= m->width; if (cx < 0) cx += m->width; }
    else if (cx < 0 || cx >= m->width) return;
    c->ps = ps; c->pt = pt;
    c->pix = (int64_t)(m->height - 1 - cy) * m->width + cx;
}

static int locator_build(const skv_mesh *m, locator *L) {
    memset(L, 0, sizeof *L);
    L->m = m;
    size_t nf = m->nf > 0 ? (size_t)m->nf : 0;
    L->fg = (face_geom *)malloc((nf ? nf : 1) * sizeof(face_geom));
    if (!L->fg) { locator_free(L); return SKV_ENOMEM; }
    int64_t nvalid = 0;
    L->fh_mem = malloc((nf ? nf : 1) * sizeof(face_hot) + 64);
    if (!L->fh_mem) { locator_free(L); return SKV_ENOMEM; }
    L->fh = (face_hot *)(((uintptr_t)L->fh_mem + 63) & ~(uintptr_t)63);
    L->cen = (struct seed_pt *)malloc((nf ? nf : 1) * sizeof(struct seed_pt));
    if (!L->cen) { locator_free(L); return SKV_ENOMEM; }
    for (size_t f = 0; f < nf; f++) {
        face_geom_build(m, (int32_t)f, &L->fg[f]);
        face_hot_build(&L->fg[f], &L->fh[f]);
        nvalid += L->fg[f].valid;
        centroid_seed(m, &L->fg[f], (int32_t)f, &L->cen[f]);
    }
    double area = (double)m->width * (double)m->height;
    double gsize = sqrt(area / (4.0 * (double)(nvalid > 0 ? nvalid : 1)));
    if (gsize < 1.0) gsize = 1.0;
    struct grid_tmp tmp = {NULL, 0, 0, NULL, 0};
    tmp.fstart = (int32_t *)malloc((nf + 1) * sizeof(int32_t));
    if (!tmp.fstart) { locator_free(L); return SKV_ENOMEM; }
    for (int attempt = 0; attempt < 40; attempt++) {
        double gw = fceil(m->width / gsize), gh = fceil(m->height / gsize);
        if (gw * gh > 4e6) { gsize *= 1.5; continue; }
        L->gw = (int32_t)gw; L->gh = (int32_t)gh; L->inv_g = 1.0 / gsize; L->gsize = gsize;
        free(L->cell_start);
        L->cell_start = (int32_t *)calloc((size_t)L->gw * L->gh + 1, sizeof(int32_t));
        if (!L->cell_start) { free(tmp.e); free(tmp.fstart); locator_free(L); return SKV_ENOMEM; }
        /* count (int32 per cell, but stop early if the total explodes), recording the entries */
        int64_t total = 0;
        int overflow = 0;
        tmp.n = 0;
        tmp.failed = 0;
        for (size_t f = 0; f < nf && !overflow; f++) {
            tmp.fstart[f] = (int32_t)tmp.n;
            total += grid_face(L, (int32_t)f, tmp.failed ? GRID_COUNT : GRID_RECORD, NULL, &tmp);
            if (total > MAX_GRID_ENTRIES) overflow = 1;
        }
        if (overflow) { gsize *= 2.0; continue; }
        tmp.fstart[nf] = (int32_t)tmp.n;
        for (size_t c = 1; c <= (size_t)L->gw * L->gh; c++) L->cell_start[c] += L->cell_start[c - 1];
        total = L->cell_start[(size_t)L->gw * L->gh];
        L->cell_faces = (struct cell_ent *)malloc((size_t)(total ? total : 1) * sizeof(struct cell_ent));
        int32_t *pos = (int32_t *)malloc(((size_t)L->gw * L->gh + 1) * sizeof(int32_t));
        if (!L->cell_faces || !pos) { free(pos); free(tmp.e); free(tmp.fstart); locator_free(L); return SKV_ENOMEM; }
        memcpy(pos, L->cell_start, ((size_t)L->gw * L->gh + 1) * sizeof(int32_t));
        /* each cell lists its faces in descending order */
        if (!tmp.failed) {
            for (size_t f = nf; f-- > 0;) {
                for (int32_t i = tmp.fstart[f]; i < tmp.fstart[f + 1]; i++) {
                    struct cell_ent *e = &L->cell_faces[pos[tmp.e[i].cell]++];
                    e->f = (int32_t)f;
                    e->q = tmp.e[i].q;
                }
            }
        } else {
            for (size_t f = nf; f-- > 0;) grid_face(L, (int32_t)f, GRID_FILL, pos, NULL);
        }
        free(pos);
        free(tmp.e);
        free(tmp.fstart);
        return SKV_OK;
    }
    free(tmp.e);
    free(tmp.fstart);
    locator_free(L);
    return SKV_ENOMEM;
}

/* Painter's-order face containing (s, t), or -1 (outside the image or every triangle). */
static int32_t locate(const locator *L, double s, double t, double *b1, double *b2) {
    const skv_mesh *m = L->m;
    double W = m->width;
    if (!isfinite(s) || !isfinite(t)) return -1;
    if (m->periodic) {
        s -= W * ffloor(s / W);
        if (s >= W || s < 0) s = 0.0;
    } else if (s < 0 || s >= W) {
        return -1;
    }
    if (t < 0 || t >= m->height) return -1;
    int32_t cy = cell_of(t, L->inv_g, L->gh), cx = cell_of(s, L->inv_g, L->gw);
    size_t cell = (size_t)cy * L->gw + cx;
    uint32_t qp = qpoint(qpos(s, L->inv_g, cx), qpos(t, L->inv_g, cy));
    const struct cell_ent *e = L->cell_faces + L->cell_start[cell], *end = L->cell_faces + L->cell_start[cell + 1];
    for (; e < end; e++) {
        if (!qpass(qp, e->q)) continue;
        if (hot_contains(L->fh, L->fg, e->f, m->periodic, W, s, t, b1, b2)) return e->f;
    }
    return -1;
}

static int mesh_ok(const skv_mesh *m) {
    return m && m->width > 0 && m->height > 0 && m->width <= SKV_MAX_SIDE && m->height <= SKV_MAX_SIDE &&
           m->nv >= 0 && m->nf >= 0 && (m->nv == 0 || m->uv) && (m->nf == 0 || m->faces);
}

/* Row span of face g at height t: the x (unshifted) where all barycentrics are >= 0. */
static inline int face_row_span(const face_geom *g, double t, double *xa, double *xb) {
    double dt = t - g->at, lo = -INFINITY, hi = INFINITY;
    double al[3] = {g->e1 * dt, g->e3 * dt, 1.0 - g->e1 * dt - g->e3 * dt};
    double be[3] = {g->e0, g->e2, -(g->e0 + g->e2)};
    for (int k = 0; k < 3; k++) {
        if (be[k] > 0) lo = MAX2(lo, -al[k] / be[k]);
        else if (be[k] < 0) hi = MIN2(hi, -al[k] / be[k]);
        else if (al[k] < 0) return 0;
    }
    lo += g->as; hi += g->as;
    lo = MAX2(lo, g->smin); hi = MIN2(hi, g->smax);
    *xa = lo; *xb = hi;
    return 1;
}

static void raster_faces(const locator *L, int32_t *faceid) {
    const skv_mesh *m = L->m;
    int32_t W = m->width, H = m->height;
    for (size_t i = 0; i < (size_t)W * H; i++) faceid[i] = -1;
    for (int32_t f = 0; f < m->nf; f++) {
        const face_geom *g = &L->fg[f];
        if (!g->valid || g->tmax < 0.5 || g->tmin > H - 0.5) continue;
        if (!m->periodic && (g->smax < 0.5 || g->smin > W - 0.5)) continue;
        double r0 = fceil(g->tmin - 0.5), r1 = ffloor(g->tmax - 0.5);
        if (r0 < 0) r0 = 0;
        if (r1 > H - 1) r1 = H - 1;
        for (int32_t ty = (int32_t)r0; ty <= (int32_t)r1; ty++) {
            double t = ty + 0.5, xa, xb;
            int32_t *rowp = faceid + (size_t)(H - 1 - ty) * W;
            if (!face_row_span(g, t, &xa, &xb)) { xa = g->smin; xb = g->smin - 1.0; }
            /* interior: certainly contained (margin far above rounding); border: tested exactly */
            double ia = xa + 1e-6, ib = xb - 1e-6;
            double ta = fceil(MAX2(xa, g->smin) - 1.5), tb = ffloor(MIN2(xb, g->smax) + 0.5);
            if (ta < fceil(g->smin - 0.5)) ta = fceil(g->smin - 0.5);
            if (tb > ffloor(g->smax - 0.5)) tb = ffloor(g->smax - 0.5);
            if (!m->periodic) {
                if (ta < 0) ta = 0;
                if (tb > W - 1) tb = W - 1;
            } else if (tb - ta >= W) {
                tb = ta + W - 1;
            }
            for (double jj = ta; jj <= tb; jj += 1.0) {
                double x = jj + 0.5;
                int32_t j = m->periodic ? (int32_t)wrap_i((int64_t)jj, W) : (int32_t)jj;
                double b1, b2;
                if ((x >= ia && x <= ib && !m->periodic) ||
                    face_contains(g, m->periodic, W, j + 0.5, t, &b1, &b2))
                    rowp[j] = f;
            }
        }
    }
}

struct skv_locator {
    skv_mesh mesh;     /* with uv/faces pointing at the copies below */
    double *uv;
    int32_t *faces;
    locator L;
};

void skv_locator_free(skv_locator *loc) {
    if (!loc) return;
    locator_free(&loc->L);
    free(loc->uv);
    free(loc->faces);
    free(loc);
}

int skv_locator_new(const skv_mesh *mesh, skv_locator **out) {
    if (!out) return SKV_EINVAL;
    *out = NULL;
    if (!mesh_ok(mesh)) return SKV_EINVAL;
    skv_locator *loc = (skv_locator *)calloc(1, sizeof *loc);
    if (!loc) return SKV_ENOMEM;
    size_t nv = (size_t)mesh->nv, nf = (size_t)mesh->nf;
    loc->uv = (double *)malloc((nv ? nv : 1) * 2 * sizeof(double));
    loc->faces = (int32_t *)malloc((nf ? nf : 1) * 3 * sizeof(int32_t));
    if (!loc->uv || !loc->faces) { skv_locator_free(loc); return SKV_ENOMEM; }
    if (nv) memcpy(loc->uv, mesh->uv, nv * 2 * sizeof(double));
    if (nf) memcpy(loc->faces, mesh->faces, nf * 3 * sizeof(int32_t));
    loc->mesh = *mesh;
    loc->mesh.uv = loc->uv;
    loc->mesh.faces = loc->faces;
    int rc = locator_build(&loc->mesh, &loc->L);
    if (rc) { skv_locator_free(loc); return rc; }
    *out = loc;
    return SKV_OK;
}

const skv_mesh *skv_locator_mesh(const skv_locator *loc) { return loc ? &loc->mesh : NULL; }

int skv_locator_face_ids(const skv_locator *loc, int32_t *faceid) {
    if (!loc || !faceid) return SKV_EINVAL;
    raster_faces(&loc->L, faceid);
    return SKV_OK;
}

int skv_face_ids(const skv_mesh *mesh, int32_t *faceid) {
    if (!mesh_ok(mesh) || !faceid) return SKV_EINVAL;
    locator L;
    int rc = locator_build(mesh, &L);
    if (rc) return rc;
    raster_faces(&L, faceid);
    locator_free(&L);
    return SKV_OK;
}

/* ------------------------------------------------------------------ furrows ---- */

enum { END_NONE = 0, END_FURROW = 1, END_BORDER = 2 };

typedef struct {
    const locator *L;
    const skv_params *p;
    const skv_field *fd;
    const int32_t *faceid;
    skv_stats *st;
    int32_t W, H, periodic;
    uint64_t rng;
    int32_t cache_face;
    double max_len;
    const uint8_t *outside; /* 1 outside the mesh (faceid < 0), or NULL: read faceid */
    int64_t b_ty_max;  /* B rows above this (t-up index) are never read again: not marked */
    int64_t vis[256]; /* pixels of the last walk (centre line), valid when nvis >= 0 */
    int nvis;
} ctx_t;

static inline int wrap_col(const ctx_t *c, int64_t cx, int32_t *col) {
    if (c->periodic) {
        int64_t w = cx % c->W;
        if (w < 0) w += c->W;
        *col = (int32_t)w;
        return 1;
    }
    if (cx < 0 || cx >= c->W) return 0;
    *col = (int32_t)cx;
    return 1;
}

/* Pixel index of the cell (cx, cy) in t-up cell coordinates; -1 outside the image. */
static inline int64_t cell_pixel(const ctx_t *c, int64_t cx, int64_t cy) {
    int32_t col;
    if (cy < 0 || cy >= c->H || !wrap_col(c, cx, &col)) return -1;
    return (int64_t)(c->H - 1 - cy) * c->W + col;
}

/* Whether (s, t) is in some triangle (any: the border test needs no painter's order). s and t
 * are finite here (points of a segment from a point inside the grid, of bounded length). */
static int inside(ctx_t *c, double s, double t) {
    double b1, b2;
    if (!(t >= 0 && t < c->H)) return 0;
    if (!c->periodic && (s < 0 || s >= c->W)) return 0;
    const locator *L = c->L;
    double ss = s;
    if (c->periodic) { ss -= c->W * ffloor(ss / c->W); if (ss >= c->W || ss < 0) ss = 0; }
    if (c->cache_face >= 0 && hot_contains(L->fh, L->fg, c->cache_face, c->periodic, c->W, ss, t, &b1, &b2))
        return 1;
    int32_t f = locate(L, s, t, &b1, &b2);
    if (f >= 0) c->cache_face = f;
    return f >= 0;
}

/* Cell walk of P + u (Q - P), u in [0, 1]. */
typedef struct {
    int64_t cx, cy;
    int sx, sy;
    double tmx, tmy, tdx, tdy, tcur;
    int64_t left;
} walker;

static void walk_init(walker *w, double ps, double pt, double qs, double qt) {
    double dx = qs - ps, dy = qt - pt;
    w->cx = (int64_t)bfloor(ps); w->cy = (int64_t)bfloor(pt);
    w->sx = dx > 0 ? 1 : (dx < 0 ? -1 : 0);
    w->sy = dy > 0 ? 1 : (dy < 0 ? -1 : 0);
    w->tdx = w->sx ? 1.0 / fabs(dx) : INFINITY;
    w->tdy = w->sy ? 1.0 / fabs(dy) : INFINITY;
    w->tmx = w->sx > 0 ? ((double)w->cx + 1.0 - ps) / dx : (w->sx < 0 ? (ps - (double)w->cx) / -dx : INFINITY);
    w->tmy = w->sy > 0 ? ((double)w->cy + 1.0 - pt) / dy : (w->sy < 0 ? (pt - (double)w->cy) / -dy : INFINITY);
    w->tcur = 0.0;
    w->left = (int64_t)(fabs(dx) + fabs(dy)) + 4;
}

/* Current cell spans [w->tcur, *tb]; returns 0 once the walk is done. */
static int walk_next(walker *w, double *ta, double *tb, int first) {
    if (!first) {
        double tn = MIN2(w->tmx, w->tmy);
        if (tn >= 1.0 || --w->left <= 0) return 0;
        if (w->tmx < w->tmy) { w->cx += w->sx; w->tcur = w->tmx; w->tmx += w->tdx; }
        else { w->cy += w->sy; w->tcur = w->tmy; w->tmy += w->tdy; }
    }
    *ta = w->tcur;
    *tb = MIN2(MIN2(w->tmx, w->tmy), 1.0);
    return 1;
}

static double bisect_border(ctx_t *c, double ps, double pt, double dx, double dy, double lo, double hi) {
    for (int k = 0; k < 10; k++) {
        double mid = 0.5 * (lo + hi);
        if (inside(c, ps + mid * dx, pt + mid * dy)) lo = mid; else hi = mid;
    }
    return lo;
}

/* Step 3: how far P -> Q0 goes before another furrow or the border. */
static double walk_segment(ctx_t *c, double ps, double pt, double qs, double qt, int32_t cur, int *reason) {
    double dx = qs - ps, dy = qt - pt;
    double last_in = 0.0, ta, tb;
    walker w;
    walk_init(&w, ps, pt, qs, qt);
    *reason = END_NONE;
    c->nvis = 0;
    for (int first = 1; walk_next(&w, &ta, &tb, first); first = 0) {
        int64_t pix = cell_pixel(c, w.cx, w.cy);
        double tm = 0.5 * (ta + tb);
        if (pix < 0 || !inside(c, ps + tm * dx, pt + tm * dy)) {
            *reason = END_BORDER;
            c->nvis = -1;
            return bisect_border(c, ps, pt, dx, dy, last_in, pix < 0 ? MAX2(ta, last_in) : tm);
        }
        last_in = tm;
        if (c->nvis >= 0) {
            if (c->nvis < 256) c->vis[c->nvis++] = pix; else c->nvis = -1;
        }
        int32_t own = c->fd->ids[pix];
        if (own != 0 && own != cur) {
            *reason = END_FURROW;
            return tm;
        }
    }
    if (!inside(c, qs, qt)) {
        *reason = END_BORDER;
        c->nvis = -1;
        return bisect_border(c, ps, pt, dx, dy, last_in, 1.0);
    }
    return 1.0;
}

/* Centre line: id and B on every pixel the segment passes through. */
static void mark_centre(ctx_t *c, double ps, double pt, double qs, double qt, int32_t cur) {
    double ta, tb;
    walker w;
    walk_init(&w, ps, pt, qs, qt);
    for (int first = 1; walk_next(&w, &ta, &tb, first); first = 0) {
        int64_t pix = cell_pixel(c, w.cx, w.cy);
        if (pix < 0) continue;
        if (c->fd->ids[pix] == 0) c->fd->ids[pix] = cur;
        c->fd->mark[pix] = 1;
    }
}

/* Antiderivative of the cross-section profile p(u), u in [-1, 1] (p(0) = 1). */
static inline double profile_F(int profile, double u) {
    if (u < -1.0) u = -1.0;
    if (u > 1.0) u = 1.0;
    switch (profile) {
    case SKV_PROFILE_V: return u - 0.5 * u * fabs(u);          /* p = 1 - |u| */
    case SKV_PROFILE_ROUND: return u - u * u * u / 3.0;        /* p = 1 - u^2 */
    default: return u;                                         /* p = 1 */
    }
}

/* Per-segment constants of the rows' x-intervals of a capsule (segment P + u v, radius R). */
typedef struct {
    double ps, pt, vx, vy, R, R2, qx, qy;
    int kind;              /* 0: point, 1: general, 2: horizontal, 3: vertical */
    double k1, k2, k3, k4; /* slab bounds: x - ps in [wy k1 + {0, k2}] and [wy k3 -+ k4] */
} capsule_t;

static inline void capsule_init(capsule_t *c, double ps, double pt, double vx, double vy, double len, double R) {
    c->ps = ps; c->pt = pt; c->vx = vx; c->vy = vy; c->R = R; c->R2 = R * R;
    c->qx = ps + vx; c->qy = pt + vy;
    double ax = fabs(vx), ay = fabs(vy);
    if (!(len > 0)) { c->kind = 0; return; }
    if (ax > 1e-12 * len && ay > 1e-12 * len) {
        c->kind = 1;
        c->k1 = -vy / vx; c->k2 = len * len / vx; c->k3 = vx / vy; c->k4 = R * len / ay;
    } else if (ax > 1e-12 * len) {
        c->kind = 2;
        c->k1 = -vy / vx; c->k2 = len * len / vx;
    } else {
        c->kind = 3;
    }
}

/* x-interval of row y within distance R of the segment; 0 if empty. */
static inline int capsule_row(const capsule_t *c, double y, double *xl, double *xr) {
    double lo = INFINITY, hi = -INFINITY, dy, h;
    dy = y - c->pt;
    if (dy * dy <= c->R2) { h = sqrt(c->R2 - dy * dy); lo = c->ps - h; hi = c->ps + h; }
    dy = y - c->qy;
    if (dy * dy <= c->R2) { h = sqrt(c->R2 - dy * dy); lo = MIN2(lo, c->qx - h); hi = MAX2(hi, c->qx + h); }
    double wy = y - c->pt;
    if (c->kind == 1 || c->kind == 2) {
        double a0 = wy * c->k1, a1 = a0 + c->k2;
        double a = MIN2(a0, a1), b = MAX2(a0, a1);
        if (c->kind == 1) {
            double m = wy * c->k3;
            a = MAX2(a, m - c->k4); b = MIN2(b, m + c->k4);
        } else if (wy * wy > c->R2) {
            a = 1; b = 0;
        }
        if (a <= b) { lo = MIN2(lo, c->ps + a); hi = MAX2(hi, c->ps + b); }
    } else if (c->kind == 3) {
        double ya = MIN2(c->pt, c->qy), yb = MAX2(c->pt, c->qy);
        if (y >= ya && y <= yb) { lo = MIN2(lo, c->ps - c->R); hi = MAX2(hi, c->ps + c->R); }
    }
    if (!(lo <= hi)) return 0;
    *xl = lo; *xr = hi;
    return 1;
}

static inline void row_range(const ctx_t *c, double xl, double xr, int64_t *s0, int64_t *s1) {
    /* xl, xr are within max_len + R of a point inside the grid: bounded */
    double a = bceil(xl - 0.5), b = bfloor(xr - 0.5);
    if (!c->periodic) {
        if (a < 0) a = 0;
        if (b > c->W - 1) b = c->W - 1;
    } else {
        double lim = 4.0 * c->W + 8.0; /* keep the casts in range */
        if (a < -lim) a = -lim;
        if (b > lim) b = lim;
        if (b - a >= c->W) b = a + c->W - 1; /* never visit a wrapped column twice */
    }
    *s0 = (int64_t)a; *s1 = (int64_t)b;
}


/* 16 bytes 0xFF then 16 bytes 0: from mark_window + 16 - n, the mask of the first n bytes of 16. */
static const uint8_t mark_window[32] = {0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF,
                                        0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF};

/* Steps 4-5: B within f_density/2 of PQ; PQ drawn with width 2 rw and depth `depth`. */
static void draw_capsule(ctx_t *c, double ps, double pt, double qs, double qt, double rw, double rd,
                         double depth) {
    double R = MAX2(rw + 0.5, rd);
    double t0 = bfloor(MIN2(pt, qt) - R), t1 = bceil(MAX2(pt, qt) + R);
    if (t0 < 0) t0 = 0;
    if (t1 > c->H - 1) t1 = c->H - 1;
    if (t1 < t0) return;
    double vx = qs - ps, vy = qt - pt, vv = vx * vx + vy * vy, len = sqrt(vv);
    double inv_vv = vv > 0 ? 1.0 / vv : 0.0;
    double rlim = rw + 0.5, rlim2 = rlim * rlim;
    double inv_rw = rw > 0 ? 1.0 / rw : 0.0;
    int profile = c->p->profile, draw = rw > 0 && depth > 0;
    float *img = c->fd->img;
    uint8_t *mark = c->fd->mark;
    const int32_t *faceid = c->faceid;
    const uint8_t *outside = c->outside;
    int64_t W = c->W;
    capsule_t cb, cd;
    /* B: the pixel centres of each row within rd of PQ form one interval */
    if (rd > 0) {
        capsule_init(&cb, ps, pt, vx, vy, len, rd);
        double b0 = bfloor(MIN2(pt, qt) - rd), b1 = bceil(MAX2(pt, qt) + rd);
        if (b0 < t0) b0 = t0;
        if (b1 > t1) b1 = t1;
        if (b1 > (double)c->b_ty_max) b1 = (double)c->b_ty_max;
        for (int64_t ty = (int64_t)b0; ty <= (int64_t)b1; ty++) {
            double xl, xr;
            if (!capsule_row(&cb, (double)ty + 0.5, &xl, &xr)) continue;
            int64_t s0, s1;
            row_range(c, xl, xr, &s0, &s1);
            if (s1 < s0) continue;
            uint8_t *row = mark + (size_t)(c->H - 1 - ty) * (size_t)W;
            int64_t a = c->periodic ? wrap_i(s0, W) : s0, n = s1 - s0 + 1;
            int64_t n1 = MIN2(n, W - a);
            if (n1 <= 16 && a + 16 <= W) {
                /* bytes [a, a + n1) set to 1, the rest of the 16 rewritten as they were: two 8-byte
                 * words, no loop (the same bytes as the loop below; the window stays in the row) */
                const uint8_t *mk = mark_window + 16 - n1;
                uint64_t m0, m1, v0, v1, ones = UINT64_C(0x0101010101010101);
                memcpy(&m0, mk, 8); memcpy(&m1, mk + 8, 8);
                memcpy(&v0, row + a, 8); memcpy(&v1, row + a + 8, 8);
                v0 = (v0 & ~m0) | (m0 & ones); v1 = (v1 & ~m1) | (m1 & ones);
                memcpy(row + a, &v0, 8); memcpy(row + a + 8, &v1, 8);
            } else if (n1 <= 16) {
                for (int64_t k = 0; k < n1; k++) row[a + k] = 1;
            } else {
                memset(row + a, 1, (size_t)n1);
            }
            if (n > n1) memset(row, 1, (size_t)(n - n1));
        }
    }
    if (!draw) return;
    capsule_init(&cd, ps, pt, vx, vy, len, rlim);
    double d0 = bfloor(MIN2(pt, qt) - rlim), d1 = bceil(MAX2(pt, qt) + rlim);
    if (d0 < t0) d0 = t0;
    if (d1 > t1) d1 = t1;
    for (int64_t ty = (int64_t)d0; ty <= (int64_t)d1; ty++) {
        double y = (double)ty + 0.5, xl, xr;
        if (!capsule_row(&cd, y, &xl, &xr)) continue;
        int64_t s0, s1;
        row_range(c, xl, xr, &s0, &s1);
        size_t rowbase = (size_t)(c->H - 1 - ty) * (size_t)W;
        double wy = y - pt;
        for (int64_t sx = s0; sx <= s1; sx++) {
            double wx = (double)sx + 0.5 - ps;
            double u = (wx * vx + wy * vy) * inv_vv;
            u = u < 0 ? 0 : (u > 1 ? 1 : u);
            double ex = wx - u * vx, ey = wy - u * vy;
            double d2 = ex * ex + ey * ey;
            size_t pix = rowbase + (size_t)(c->periodic ? wrap_i(sx, W) : sx);
            if (d2 < rlim2 && (outside ? !outside[pix] : faceid[pix] >= 0)) {
                double d = sqrt(d2), cov;
                if (profile == SKV_PROFILE_FLAT) cov = MIN2(d + 0.5, rw) - MAX2(d - 0.5, -rw);
                else cov = rw * (profile_F(profile, (d + 0.5) * inv_rw) - profile_F(profile, (d - 0.5) * inv_rw));
                if (cov > 1.0) cov = 1.0;
                double v = 1.0 - depth * cov;
                if (v < 0) v = 0;
                float fv = (float)v, old = img[pix];
                img[pix] = fv < old ? fv : old; /* branch-free min: img may hold another field */
            }
        }
    }
}

static inline double clampd(double x, double lo, double hi) {
    if (!(x >= lo)) return lo; /* also NaN -> lo */
    return x > hi ? hi : x;
}

static double sample_angle(ctx_t *c, double a) {
    a = fabs(a);
    if (!(a > 0) || !isfinite(a)) return 0.0;
    switch (c->p->angle_dist) {
    case SKV_ANGLE_UNIFORM_FULL: return (2.0 * rng_uniform(&c->rng) - 1.0) * a;
    case SKV_ANGLE_NORMAL: {
        double u1 = rng_uniform(&c->rng), u2 = rng_uniform(&c->rng);
        double z = sqrt(-2.0 * log(1.0 - u1)) * cos(6.283185307179586 * u2);
        return clampd(0.5 * a * z, -3.141592653589793, 3.141592653589793);
    }
    case SKV_ANGLE_SIGN: return (rng_next(&c->rng) >> 63) ? a : -a;
    default: return (rng_uniform(&c->rng) - 0.5) * a;
    }
}

/* One half of a furrow from (ps, pt) along sign * F. */
static void furrow_half(ctx_t *c, double ps, double pt, double sign, int32_t cur) {
    const skv_params *p = c->p;
    const skv_mesh *m = c->L->m;
    const double *dir = c->fd->dir, *mag = c->fd->mag, *fsc = c->fd->face_scale;
    double nlimit = INFINITY;
    int64_t nseg = 0;
    int64_t maxseg = p->max_segments > 0 ? p->max_segments : 1;
    for (;;) {
        if (c->fd->cancel && *c->fd->cancel) { c->st->cancelled = 1; return; }
        double b1, b2;
        int32_t f = locate(c->L, ps, pt, &b1, &b2);
        if (f < 0) { c->st->end_border++; return; }
        c->cache_face = f;
        double b0 = 1.0 - b1 - b2;
        const int32_t *fv = m->faces + 3 * (size_t)f;
        double dx = sign * (b0 * dir[2 * (size_t)fv[0]] + b1 * dir[2 * (size_t)fv[1]] + b2 * dir[2 * (size_t)fv[2]]);
        double dy = sign * (b0 * dir[2 * (size_t)fv[0] + 1] + b1 * dir[2 * (size_t)fv[1] + 1] + b2 * dir[2 * (size_t)fv[2] + 1]);
        double x = sqrt(dx * dx + dy * dy);
        if (!isfinite(x) || !(x > 1e-12)) { c->st->end_nodir++; return; }
        double xf = x, lenfac = 1.0, widfac = 1.0;
        if (p->compensate && mag) {
            xf = b0 * mag[fv[0]] + b1 * mag[fv[1]] + b2 * mag[fv[2]];
            if (!isfinite(xf) || !(xf > 1e-12)) { c->st->end_nodir++; return; }
            lenfac = clampd(x / xf, 0.05, 20.0);
            widfac = fsc ? clampd(fsc[f], 0.05, 20.0) : 1.0;
        }
        double th = sample_angle(c, p->angle0 + p->angle1 * xf);
        double cs = cos(th), sn = sin(th);
        double ux = (cs * dx - sn * dy) / x, uy = (sn * dx + cs * dy) / x;
        double len = clampd(p->len_scale * (p->length0 + p->length1 * xf) * lenfac, 0.0, c->max_len);
        double dens = clampd(p->width_scale * (p->density0 + p->density1 * xf) * widfac, 0.0, c->max_len);
        double wid = clampd(p->width_scale * (p->width0 + p->width1 * xf) * widfac, 0.0, c->max_len);
        if (wid < p->min_width) wid = clampd(p->min_width, 0.0, c->max_len);
        double depth = clampd(p->depth_scale * (p->depth0 + xf * (p->depth1 + xf * p->depth2)), 0.0, 1.0);
        double qs = ps + len * ux, qt = pt + len * uy;
        int reason;
        double tq = walk_segment(c, ps, pt, qs, qt, cur, &reason);
        qs = ps + tq * (qs - ps);
        qt = pt + tq * (qt - pt);
        if (c->nvis >= 0) { /* the walk's cells are the centre line's */
            for (int k = 0; k < c->nvis; k++) {
                int64_t pix = c->vis[k];
                if (c->fd->ids[pix] == 0) c->fd->ids[pix] = cur;
                c->fd->mark[pix] = 1;
            }
        } else {
            mark_centre(c, ps, pt, qs, qt, cur);
        }
        draw_capsule(c, ps, pt, qs, qt, 0.5 * wid, 0.5 * dens, depth);
        nseg++;
        int code = reason == END_FURROW ? 1 : reason == END_BORDER ? 2 : (nlimit <= 0 || nseg >= maxseg) ? 3 : 0;
        if (c->fd->segs && c->st->segments < c->fd->segs_cap) {
            double *r = c->fd->segs + 6 * (size_t)c->st->segments;
            r[0] = ps; r[1] = pt; r[2] = qs; r[3] = qt; r[4] = sign * cur; r[5] = code;
        }
        c->st->segments++;
        if (code == 1) { c->st->end_furrow++; return; }
        if (code == 2) { c->st->end_border++; return; }
        if (code == 3) { c->st->end_limit++; return; }
        double fl = ffloor(clampd(p->limit0 + p->limit1 * xf, -1e9, 1e9));
        nlimit = MIN2(nlimit, fl) - 1.0;
        ps = qs; pt = qt;
        if (c->periodic) ps -= c->W * ffloor(ps / c->W);
    }
}

/* Whether the field has a direction at (ps, pt): a seed without one draws nothing (no id). */
static int has_direction(ctx_t *c, double ps, double pt) {
    double b1, b2;
    int32_t f = locate(c->L, ps, pt, &b1, &b2);
    if (f < 0) return 0;
    const int32_t *fv = c->L->m->faces + 3 * (size_t)f;
    const double *dir = c->fd->dir;
    double b0 = 1.0 - b1 - b2;
    double dx = b0 * dir[2 * (size_t)fv[0]] + b1 * dir[2 * (size_t)fv[1]] + b2 * dir[2 * (size_t)fv[2]];
    double dy = b0 * dir[2 * (size_t)fv[0] + 1] + b1 * dir[2 * (size_t)fv[1] + 1] + b2 * dir[2 * (size_t)fv[2] + 1];
    double x = sqrt(dx * dx + dy * dy);
    if (!isfinite(x) || !(x > 1e-12)) return 0;
    if (c->p->compensate && c->fd->mag) {
        const double *mag = c->fd->mag;
        double m = b0 * mag[fv[0]] + b1 * mag[fv[1]] + b2 * mag[fv[2]];
        if (!isfinite(m) || !(m > 1e-12)) return 0;
    }
    return 1;
}

static void furrow(ctx_t *c, double ps, double pt, int32_t cur) {
    if (c->fd->seeds && cur <= c->fd->seeds_cap) {
        c->fd->seeds[2 * (size_t)(cur - 1)] = ps;
        c->fd->seeds[2 * (size_t)(cur - 1) + 1] = pt;
    }
    c->st->furrows++;
    furrow_half(c, ps, pt, 1.0, cur);
    furrow_half(c, ps, pt, -1.0, cur);
}

/* (img is checked by the callers: skv_rasterize* accept NULL, meaning "draw into h0") */
static int field_ok(const skv_params *params, const skv_field *field) {
    return field && field->dir && field->ids && field->mark && (!params->compensate || field->mag) &&
           (field->seeds_cap <= 0 || field->seeds) && (field->segs_cap <= 0 || field->segs);
}

static void draw_field_loc(const locator *Lp, const int32_t *faceid, const uint8_t *outside,
                           const skv_params *params, const skv_field *field, skv_stats *stats) {
    const locator L = *Lp;
    const skv_mesh *mesh = L.m;
    memset(stats, 0, sizeof *stats);
    ctx_t c;
    memset(&c, 0, sizeof c);
    c.L = &L; c.p = params; c.fd = field; c.faceid = faceid; c.st = stats;
    c.W = mesh->width; c.H = mesh->height; c.periodic = mesh->periodic != 0;
    c.rng = mix64(field->seed ^ UINT64_C(0xD1B54A32D192ED03));
    c.cache_face = -1;
    c.max_len = 4.0 * ((double)c.W + (double)c.H);
    c.b_ty_max = c.H - 1;
    c.outside = outside;
    int32_t nid = 0;
    const int32_t id_max = INT32_MAX - 1;
    size_t npix = (size_t)c.W * c.H;

    if (params->centroids && mesh->nf > 0) {
        perm_t pm;
        perm_init(&pm, (uint64_t)mesh->nf, field->seed ^ UINT64_C(0xA0761D6478BD642F));
        for (int64_t k = 0; k < mesh->nf && nid < id_max; k++) {
            int32_t f = params->order == SKV_ORDER_SHUFFLED ? (int32_t)perm_apply(&pm, (uint64_t)k) : (int32_t)k;
            const struct seed_pt *sp = &L.cen[f]; /* precomputed: invalid face or off the image: -1 */
            if (field->cancel && *field->cancel) { stats->cancelled = 1; return; }
            int64_t pix = sp->pix;
            if (pix < 0) continue;
            double ps = sp->ps, pt = sp->pt;
            stats->seeds_tested++;
            if (field->mark[pix]) continue;
            if (!has_direction(&c, ps, pt)) continue;
            furrow(&c, ps, pt, ++nid);
        }
    }
    if (params->pixels) {
        perm_t pm;
        int shuffled = params->order == SKV_ORDER_SHUFFLED;
        if (shuffled) perm_init(&pm, (uint64_t)npix, field->seed ^ UINT64_C(0xE7037ED1A0B428DB));
        for (size_t k = 0; k < npix && nid < id_max; k++) {
            if (field->cancel && *field->cancel) { stats->cancelled = 1; return; }
            size_t pix;
            if (shuffled) {
                pix = (size_t)perm_apply(&pm, k);
                if (field->mark[pix]) continue;
            } else { /* jump to the next pixel not in B */
                const uint8_t *z = (const uint8_t *)memchr(field->mark + k, 0, npix - k);
                if (!z) break;
                k = pix = (size_t)(z - field->mark);
                /* the raster scan never reads B above its row again: stop marking there */
                c.b_ty_max = c.H - 1 - (int64_t)(pix / c.W);
            }
            if (faceid[pix] < 0) continue;
            stats->seeds_tested++;
            int32_t row = (int32_t)(pix / c.W), col = (int32_t)(pix % c.W);
            double ps = col + 0.5, pt = (double)(c.H - row) - 0.5;
            if (!has_direction(&c, ps, pt)) continue;
            furrow(&c, ps, pt, ++nid);
        }
    }
}

int skv_draw_field(const skv_mesh *mesh, const int32_t *faceid, const skv_params *params,
                   const skv_field *field, skv_stats *stats) {
    if (!mesh_ok(mesh) || !faceid || !params || !stats || !field_ok(params, field) || !field->img) return SKV_EINVAL;
    locator L;
    int rc = locator_build(mesh, &L);
    if (rc) return rc;
    draw_field_loc(&L, faceid, NULL, params, field, stats);
    locator_free(&L);
    return SKV_OK;
}

typedef struct {
    const locator *L;
    const int32_t *faceid;
    const skv_params *params;
    skv_field fd;           /* the caller's, with img redirected to h0 when it is NULL */
    skv_stats *st;
    uint8_t *outside;
    int build_outside;      /* 1: derive outside from faceid in this field's initialisation pass */
    int init_img;           /* 0: fd.img is h0 (the caller's img was NULL), drawn into as it is */
    size_t n;
} field_task;

static void field_task_run(void *p) {
    field_task *t = (field_task *)p;
    size_t n = t->n;
    float *img = t->fd.img;
    uint8_t *mark = t->fd.mark, *outside = t->outside;
    if (t->init_img)
        for (size_t i = 0; i < n; i++) img[i] = 1.0f;
    memset(t->fd.ids, 0, n * sizeof(int32_t));
    if (t->build_outside) {
        const int32_t *faceid = t->faceid;
        for (size_t i = 0; i < n; i++) {
            uint8_t o = (uint8_t)(faceid[i] < 0);
            outside[i] = o;
            mark[i] = o;
        }
    } else {
        memcpy(mark, outside, n);
    }
    draw_field_loc(t->L, t->faceid, outside, t->params, &t->fd, t->st);
}

int skv_rasterize_loc(const skv_locator *loc, const skv_params *params, int32_t *faceid, int compute_faceid,
                      const skv_field *fields, int nfields, float *h0, skv_stats *stats, int threads) {
    if (!loc || !faceid || !params || !h0 || !stats || nfields < 0 || nfields > 2 || (nfields > 0 && !fields))
        return SKV_EINVAL;
    const skv_mesh *mesh = &loc->mesh;
    size_t n = (size_t)mesh->width * mesh->height;
    for (int k = 0; k < nfields; k++) {
        if (!field_ok(params, &fields[k]) || (k > 0 && fields[k].img == h0)) return SKV_EINVAL;
    }
    if (compute_faceid) raster_faces(&loc->L, faceid);
    /* B starts TRUE outside the mesh (no furrow can start there), so the seed loop only reads B */
    uint8_t *outside = nfields > 0 ? (uint8_t *)malloc(n ? n : 1) : NULL;
    if (nfields > 0 && !outside) return SKV_ENOMEM;
    if (nfields == 0 || fields[0].img != h0)
        for (size_t i = 0; i < n; i++) h0[i] = 1.0f;
    field_task t[2];
    for (int k = 0; k < nfields; k++) {
        t[k].L = &loc->L; t[k].faceid = faceid; t[k].params = params; t[k].fd = fields[k];
        t[k].st = &stats[k]; t[k].outside = outside; t[k].n = n; t[k].build_outside = k == 0;
        /* img NULL: the field is min-drawn straight into h0 (what the min-merge of its own image would
         * give, bit for bit: the minimum does not depend on the order, and drawing never reads img) */
        t[k].init_img = fields[k].img != NULL;
        if (!fields[k].img) t[k].fd.img = h0;
    }
    /* the fields run in parallel only when they share no buffer */
    int separate = nfields == 2 && fields[0].img && fields[1].img && fields[0].ids != fields[1].ids &&
                   fields[0].mark != fields[1].mark && fields[0].img != fields[1].img &&
                   (fields[0].seeds != fields[1].seeds || !fields[0].seeds) &&
                   (fields[0].segs != fields[1].segs || !fields[0].segs);
    if (nfields == 2 && separate && threads > 1) {
        for (size_t i = 0; i < n; i++) outside[i] = (uint8_t)(faceid[i] < 0);
        t[0].build_outside = 0;
        run_pair(field_task_run, &t[0], &t[1], threads);
        if (fields[0].img != h0) skv_min_merge(h0, fields[0].img, n);
        skv_min_merge(h0, fields[1].img, n);
    } else {
        for (int k = 0; k < nfields; k++) {
            field_task_run(&t[k]);
            if (fields[k].img && fields[k].img != h0) skv_min_merge(h0, fields[k].img, n);
        }
    }
    if (nfields > 0) {
        /* furrows are drawn only inside the mesh, so h0 is exactly 1 outside it: the lowered mesh
         * texels are the texels below 1 (two plain loops the compiler vectorises, in blocks) */
        int64_t cov = 0, out = 0;
        for (size_t i0 = 0; i0 < n; i0 += 4096) {
            size_t i1 = MIN2(n, i0 + 4096);
            int32_t cb = 0, ob = 0;
            for (size_t i = i0; i < i1; i++) cb += h0[i] < 1.0f;
            for (size_t i = i0; i < i1; i++) ob += outside[i];
            cov += cb; out += ob;
        }
        stats[0].covered = cov;
        stats[0].inside = (int64_t)n - out;
    }
    free(outside);
    for (int k = 0; k < nfields; k++)
        if (stats[k].cancelled) return SKV_ECANCELED;
    return SKV_OK;
}

int skv_rasterize(const skv_mesh *mesh, const skv_params *params, int32_t *faceid, int compute_faceid,
                  const skv_field *fields, int nfields, float *h0, skv_stats *stats) {
    if (!mesh_ok(mesh)) return SKV_EINVAL;
    skv_locator *loc;
    int rc = skv_locator_new(mesh, &loc);
    if (rc) return rc;
    rc = skv_rasterize_loc(loc, params, faceid, compute_faceid, fields, nfields, h0, stats, 1);
    skv_locator_free(loc);
    return rc;
}

void skv_min_merge(float *h, const float *img, size_t n) {
    for (size_t i = 0; i < n; i++) h[i] = img[i] < h[i] ? img[i] : h[i];
}

int skv_gather_texels(float *img, int64_t n, int32_t k, int64_t m, const int64_t *dst, const int64_t *src) {
    if (k < 1 || n < 0 || m < 0 || (m > 0 && (!img || !dst || !src))) return SKV_EINVAL;
    if (k == 1) { /* the height: one float a texel */
        for (int64_t j = 0; j < m; j++)
            if ((uint64_t)dst[j] < (uint64_t)n && (uint64_t)src[j] < (uint64_t)n) img[dst[j]] = img[src[j]];
    } else if (k == 3) { /* a normal map */
        for (int64_t j = 0; j < m; j++)
            if ((uint64_t)dst[j] < (uint64_t)n && (uint64_t)src[j] < (uint64_t)n) {
                float *o = img + 3 * dst[j];
                const float *i = img + 3 * src[j];
                o[0] = i[0]; o[1] = i[1]; o[2] = i[2];
            }
    } else {
        for (int64_t j = 0; j < m; j++)
            if ((uint64_t)dst[j] < (uint64_t)n && (uint64_t)src[j] < (uint64_t)n)
                memmove(img + (size_t)k * (size_t)dst[j], img + (size_t)k * (size_t)src[j], sizeof(float) * (size_t)k);
    }
    return 0;
}

typedef struct {
    const float *h0, *hb;  /* hb: NULL, or the second height (h0 is then the minimum of the two) */
    float *out, *min_out;  /* min_out: where that minimum goes (with hb) */
    const int32_t *faceid;
    size_t i0, i1;
    uint64_t key;
    float k;
    int64_t below;         /* with hb: the minimum's texels below 1 */
} noise_task;

/* np.minimum's: a NaN in either gives a NaN. */
static inline float min_nan(float a, float b) { return a != a ? a : (b != b ? b : (a < b ? a : b)); }

static void noise_run(void *p) {
    noise_task *t = (noise_task *)p;
    int64_t below = 0;
    int hash = !(t->k == 0.0f && !signbit(t->k)); /* no noise: the clamp alone, without the hashes */
    for (size_t i = t->i0; i < t->i1; i++) {
        float v = t->h0[i];
        if (t->hb) {
            v = min_nan(v, t->hb[i]);
            t->min_out[i] = v;
            below += v < 1.0f;
        }
        if (t->faceid[i] >= 0) {
            if (hash) {
                float r = (float)(mix64(t->key + (uint64_t)i * UINT64_C(0x9E3779B97F4A7C15)) >> 40) * (1.0f / 16777216.0f);
                v = v - r * t->k;
            }
            if (v < 0.0f) v = 0.0f;
            if (v > 1.0f) v = 1.0f;
            if (v != v) v = 0.0f;
        }
        t->out[i] = v;
    }
    t->below = below;
}

static int64_t noise_pair(const float *h0, const float *hb, float *min_out, float *out, const int32_t *faceid,
                          size_t n, double k_noise, uint64_t seed, int threads) {
    noise_task t[2];
    t[0].h0 = h0; t[0].hb = hb; t[0].out = out; t[0].min_out = min_out; t[0].faceid = faceid;
    t[0].key = mix64(seed ^ UINT64_C(0x2545F4914F6CDD1D));
    t[0].k = (float)clampd(k_noise, -1e6, 1e6);
    t[0].below = 0;
    t[1] = t[0];
    t[0].i0 = 0; t[0].i1 = threads > 1 ? n / 2 : n;
    t[1].i0 = t[0].i1; t[1].i1 = n;
    run_pair(noise_run, &t[0], threads > 1 ? &t[1] : NULL, threads);
    return t[0].below + (threads > 1 ? t[1].below : 0);
}

void skv_apply_noise(const float *h0, float *out, const int32_t *faceid, size_t n, double k_noise,
                     uint64_t seed, int threads) {
    if (!h0 || !out || !faceid) return;
    noise_pair(h0, NULL, NULL, out, faceid, n, k_noise, seed, threads);
}

int64_t skv_min_noise(const float *ha, const float *hb, float *h0, float *out, const int32_t *faceid, size_t n,
                      double k_noise, uint64_t seed, int threads) {
    if (!ha || !hb || !h0 || !out || !faceid) return -1;
    return noise_pair(ha, hb, h0, out, faceid, n, k_noise, seed, threads);
}

/* ------------------------------------------------------------------ normal map ---- */

static inline void normalize3(double v[3], double fx, double fy, double fz) {
    double l = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (!(l > 1e-30) || !isfinite(l)) { v[0] = fx; v[1] = fy; v[2] = fz; return; }
    v[0] /= l; v[1] /= l; v[2] /= l;
}

int skv_interpolate_vertices(const skv_mesh *mesh, const int32_t *faceid, const double *values, int32_t k,
                             int32_t unit, float *out_f, double *out_d, volatile int *cancel) {
    if (!mesh_ok(mesh) || !faceid || (!out_f && !out_d) || k < 1 || k > 16 || (unit && k != 3) ||
        (mesh->nv > 0 && !values))
        return SKV_EINVAL;
    int32_t W = mesh->width, H = mesh->height;
    double Wd = W;
    face_geom g;
    int32_t gface = -1;
    for (int32_t i = 0; i < H; i++) {
        if ((i & 63) == 0 && cancel && *cancel) return SKV_ECANCELED;
        for (int32_t j = 0; j < W; j++) {
            size_t pix = (size_t)i * W + j;
            int32_t f = faceid[pix];
            double v[16] = {0.0};
            if (unit) v[2] = 1.0; /* outside: (0, 0, 1) for unit normals, 0 otherwise */
            if (f >= 0 && f < mesh->nf) {
                if (f != gface) { face_geom_build(mesh, f, &g); gface = f; }
                double b1 = 0, b2 = 0;
                if (g.valid && face_contains(&g, mesh->periodic, Wd, j + 0.5, H - i - 0.5, &b1, &b2)) {
                    const int32_t *fv = mesh->faces + 3 * (size_t)f;
                    double b[3] = {1.0 - b1 - b2, b1, b2};
                    if (unit) v[2] = 0.0;
                    for (int c = 0; c < 3; c++)
                        for (int32_t a = 0; a < k; a++) v[a] += b[c] * values[(size_t)k * fv[c] + a];
                    if (unit) normalize3(v, 0.0, 0.0, 1.0);
                }
            }
            for (int32_t a = 0; a < k; a++) {
                if (out_f) out_f[(size_t)k * pix + a] = (float)v[a];
                else out_d[(size_t)k * pix + a] = v[a];
            }
        }
    }
    return SKV_OK;
}

int skv_base_normals(const skv_mesh *mesh, const int32_t *faceid, const double *normals, float *out_base,
                     volatile int *cancel) {
    return skv_interpolate_vertices(mesh, faceid, normals, 3, 1, out_base, NULL, cancel);
}

typedef struct {
    const skv_mesh *mesh; const int32_t *faceid; const double *frames; const float *in; float *out;
    int32_t i0, i1;
    volatile int *cancel;
    int cancelled;
} frame_task;

/* Rows i0..i1-1 of skv_frame_normals. */
static void frame_run(void *p) {
    frame_task *t = (frame_task *)p;
    const skv_mesh *mesh = t->mesh;
    int32_t W = mesh->width, H = mesh->height;
    double Wd = W;
    face_geom g;
    int32_t gface = -1;
    for (int32_t i = t->i0; i < t->i1; i++) {
        if (((i - t->i0) & 63) == 0 && t->cancel && *t->cancel) { t->cancelled = 1; return; }
        for (int32_t j = 0; j < W; j++) {
            size_t pix = (size_t)i * W + j;
            float *o = t->out + 3 * pix;
            o[0] = o[1] = o[2] = 0.0f;
            int32_t f = t->faceid[pix];
            if (f < 0 || f >= mesh->nf) continue;
            if (f != gface) { face_geom_build(mesh, f, &g); gface = f; }
            double b1 = 0, b2 = 0;
            if (!g.valid || !face_contains(&g, mesh->periodic, Wd, j + 0.5, H - i - 0.5, &b1, &b2)) continue;
            const int32_t *fv = mesh->faces + 3 * (size_t)f;
            double b[3] = {1.0 - b1 - b2, b1, b2}, v[3] = {0.0, 0.0, 0.0};
            const float *n = t->in + 3 * pix;
            for (int r = 0; r < 3; r++) { /* row r of the frame, interpolated and normalised */
                double e[3] = {0.0, 0.0, 0.0};
                for (int c = 0; c < 3; c++)
                    for (int a = 0; a < 3; a++) e[a] += b[c] * t->frames[9 * (size_t)fv[c] + 3 * r + a];
                normalize3(e, 0.0, 0.0, 1.0);
                for (int a = 0; a < 3; a++) v[a] += (double)n[r] * e[a];
            }
            double l = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
            if (!isfinite(l)) continue; /* a non-finite input normal: 0, "use the vertex normal" */
            if (!(l > 1e-12)) l = 1e-12;
            for (int a = 0; a < 3; a++) o[a] = (float)(v[a] / l);
        }
    }
}

int skv_frame_normals(const skv_mesh *mesh, const int32_t *faceid, const double *frames, const float *in,
                      float *out, int threads, volatile int *cancel) {
    if (!mesh_ok(mesh) || !faceid || !in || !out || (mesh->nv > 0 && !frames)) return SKV_EINVAL;
    frame_task t[2];
    t[0].mesh = mesh; t[0].faceid = faceid; t[0].frames = frames; t[0].in = in; t[0].out = out;
    t[0].cancel = cancel; t[0].cancelled = 0;
    t[1] = t[0];
    t[0].i0 = 0; t[0].i1 = threads > 1 ? mesh->height / 2 : mesh->height;
    t[1].i0 = t[0].i1; t[1].i1 = mesh->height;
    run_pair(frame_run, &t[0], threads > 1 ? &t[1] : NULL, threads);
    return t[0].cancelled || (threads > 1 && t[1].cancelled) ? SKV_ECANCELED : SKV_OK;
}

static inline float rnorm3f(float x, float y, float z) {
    float l2 = x * x + y * y + z * z;
    return l2 > 1e-30f && l2 < 1e30f ? 1.0f / sqrtf(l2) : 0.0f;
}

typedef struct {
    int32_t W, H, periodic, i0, i1;
    const int32_t *faceid;
    const float *base, *h;
    float ks, kt;
    float *out_world, *out_tangent;
    volatile int *cancel;
    int cancelled;
} perturb_task;

/* One texel of the world-space map: base normal n, height differences hs (to the right) and ht (up),
 * inside the mesh or not; the same operations as perturb_run's loop, without branches (an outside
 * texel computes a value and takes (0, 0, 1)). */
static inline void perturb_texel(const float *n, float hs, float ht, float ks, float kt, int in, float *out) {
    hs = (hs >= -1e30f) & (hs <= 1e30f) ? hs : 0.0f; /* (NaN: 0; & not &&: no branch) */
    ht = (ht >= -1e30f) & (ht <= 1e30f) ? ht : 0.0f;
    hs *= ks; ht *= kt;
    float nx = n[0], ny = n[1], nz = n[2];
    float Nx = nx - hs * (ny * ny + nz * nz) + ht * (nx * ny);
    float Ny = ny + hs * (nx * ny) - ht * (nx * nx + nz * nz);
    float Nz = nz + hs * (nx * nz) + ht * (ny * nz);
    float l2 = Nx * Nx + Ny * Ny + Nz * Nz;
    int ok = (l2 > 1e-30f) & (l2 < 1e30f);
    float r = 1.0f / sqrtf(ok ? l2 : 1.0f);
    Nx = ok ? Nx * r : nx; Ny = ok ? Ny * r : ny; Nz = ok ? Nz * r : nz;
    out[0] = in ? Nx : 0.0f;
    out[1] = in ? Ny : 0.0f;
    out[2] = in ? Nz : 1.0f;
}

#if defined(__SSE2__)
/* sel(m, a, b): a where m is set, else b. */
static inline __m128 sel4(__m128 m, __m128 a, __m128 b) { return _mm_or_ps(_mm_and_ps(m, a), _mm_andnot_ps(m, b)); }

/* perturb_texel on texels j .. j + 3 at once (SSE: the same operations in the same order per lane,
 * so the same values; the three components de-interleaved from and into (x, y, z) triples). */
static inline void perturb_texel4(const float *n, const float *hr, const float *hu, __m128 up, __m128 ks, __m128 kt,
                                  const int32_t *fid, float *out) {
    __m128 in = _mm_castsi128_ps(_mm_cmpgt_epi32(_mm_loadu_si128((const __m128i *)fid), _mm_set1_epi32(-1)));
    if (_mm_movemask_ps(in) == 0) { /* all four outside the mesh: (0, 0, 1), their normals and heights unread */
        _mm_storeu_ps(out, _mm_set_ps(0.0f, 1.0f, 0.0f, 0.0f));     /* (_mm_set_ps: the last lane first) */
        _mm_storeu_ps(out + 4, _mm_set_ps(0.0f, 0.0f, 1.0f, 0.0f));
        _mm_storeu_ps(out + 8, _mm_set_ps(1.0f, 0.0f, 0.0f, 1.0f));
        return;
    }
    __m128 a = _mm_loadu_ps(n), b = _mm_loadu_ps(n + 4), c = _mm_loadu_ps(n + 8);
    __m128 t1 = _mm_shuffle_ps(b, c, _MM_SHUFFLE(0, 1, 0, 2));
    __m128 nx = _mm_shuffle_ps(a, t1, _MM_SHUFFLE(2, 0, 3, 0));
    t1 = _mm_shuffle_ps(a, b, _MM_SHUFFLE(0, 0, 0, 1));
    __m128 t2 = _mm_shuffle_ps(b, c, _MM_SHUFFLE(0, 2, 0, 3));
    __m128 ny = _mm_shuffle_ps(t1, t2, _MM_SHUFFLE(2, 0, 2, 0));
    t1 = _mm_shuffle_ps(a, b, _MM_SHUFFLE(0, 1, 0, 2));
    t2 = _mm_shuffle_ps(c, c, _MM_SHUFFLE(0, 3, 0, 0));
    __m128 nz = _mm_shuffle_ps(t1, t2, _MM_SHUFFLE(2, 0, 2, 0));
    __m128 hc = _mm_loadu_ps(hr), lo = _mm_set1_ps(-1e30f), hi = _mm_set1_ps(1e30f);
    __m128 hs = _mm_sub_ps(_mm_loadu_ps(hr + 1), hc), ht = _mm_mul_ps(_mm_sub_ps(_mm_loadu_ps(hu), hc), up);
    hs = _mm_and_ps(_mm_and_ps(_mm_cmpge_ps(hs, lo), _mm_cmple_ps(hs, hi)), hs);
    ht = _mm_and_ps(_mm_and_ps(_mm_cmpge_ps(ht, lo), _mm_cmple_ps(ht, hi)), ht);
    hs = _mm_mul_ps(hs, ks);
    ht = _mm_mul_ps(ht, kt);
    __m128 xy = _mm_mul_ps(nx, ny);
    __m128 Nx = _mm_add_ps(_mm_sub_ps(nx, _mm_mul_ps(hs, _mm_add_ps(_mm_mul_ps(ny, ny), _mm_mul_ps(nz, nz)))),
                           _mm_mul_ps(ht, xy));
    __m128 Ny = _mm_sub_ps(_mm_add_ps(ny, _mm_mul_ps(hs, xy)),
                           _mm_mul_ps(ht, _mm_add_ps(_mm_mul_ps(nx, nx), _mm_mul_ps(nz, nz))));
    __m128 Nz = _mm_add_ps(_mm_add_ps(nz, _mm_mul_ps(hs, _mm_mul_ps(nx, nz))), _mm_mul_ps(ht, _mm_mul_ps(ny, nz)));
    __m128 l2 = _mm_add_ps(_mm_add_ps(_mm_mul_ps(Nx, Nx), _mm_mul_ps(Ny, Ny)), _mm_mul_ps(Nz, Nz));
    __m128 one = _mm_set1_ps(1.0f), zero = _mm_setzero_ps();
    __m128 ok = _mm_and_ps(_mm_cmpgt_ps(l2, _mm_set1_ps(1e-30f)), _mm_cmplt_ps(l2, hi));
    __m128 r = _mm_div_ps(one, _mm_sqrt_ps(sel4(ok, l2, one)));
    Nx = sel4(ok, _mm_mul_ps(Nx, r), nx);
    Ny = sel4(ok, _mm_mul_ps(Ny, r), ny);
    Nz = sel4(ok, _mm_mul_ps(Nz, r), nz);
    Nx = sel4(in, Nx, zero);
    Ny = sel4(in, Ny, zero);
    Nz = sel4(in, Nz, one);
    t1 = _mm_shuffle_ps(Nx, Ny, _MM_SHUFFLE(0, 0, 0, 0));
    t2 = _mm_shuffle_ps(Nz, Nx, _MM_SHUFFLE(0, 1, 0, 0));
    _mm_storeu_ps(out, _mm_shuffle_ps(t1, t2, _MM_SHUFFLE(2, 0, 2, 0)));
    t1 = _mm_shuffle_ps(Ny, Nz, _MM_SHUFFLE(0, 1, 0, 1));
    t2 = _mm_shuffle_ps(Nx, Ny, _MM_SHUFFLE(0, 2, 0, 2));
    _mm_storeu_ps(out + 4, _mm_shuffle_ps(t1, t2, _MM_SHUFFLE(2, 0, 2, 0)));
    t1 = _mm_shuffle_ps(Nz, Nx, _MM_SHUFFLE(0, 3, 0, 2));
    t2 = _mm_shuffle_ps(Ny, Nz, _MM_SHUFFLE(0, 3, 0, 3));
    _mm_storeu_ps(out + 8, _mm_shuffle_ps(t1, t2, _MM_SHUFFLE(2, 0, 2, 0)));
}
#endif

/* Row i of the world-space map alone (no tangent map), four texels at a time where SSE2 is there:
 * the same values as perturb_run's loop. */
static void perturb_row_world(const perturb_task *q, int32_t i) {
    int32_t W = q->W;
    size_t row = (size_t)i * W;
    const int32_t *fid = q->faceid + row;
    const float *base = q->base + 3 * row, *hr = q->h + row, *hu = i > 0 ? hr - W : hr;
    float *out = q->out_world + 3 * row, ks = q->ks, kt = q->kt, up = i > 0 ? 1.0f : 0.0f;
    int32_t last = W - 1, j = 0;
#if defined(__SSE2__)
    __m128 up4 = _mm_set1_ps(up), ks4 = _mm_set1_ps(ks), kt4 = _mm_set1_ps(kt);
    for (; j + 4 <= last; j += 4) /* (reads hr[j + 4] <= hr[last]) */
        perturb_texel4(base + 3 * j, hr + j, hu + j, up4, ks4, kt4, fid + j, out + 3 * j);
#endif
    for (; j < last; j++)
        perturb_texel(base + 3 * j, hr[j + 1] - hr[j], (hu[j] - hr[j]) * up, ks, kt, fid[j] >= 0, out + 3 * j);
    /* the last column's right neighbour: across the seam (periodic), or none */
    float hn = q->periodic ? hr[0] : hr[last];
    perturb_texel(base + 3 * last, hn - hr[last], (hu[last] - hr[last]) * up, ks, kt, fid[last] >= 0, out + 3 * last);
}

static void perturb_run(void *p) {
    perturb_task *q = (perturb_task *)p;
    if (q->out_world && !q->out_tangent) {
        for (int32_t i = q->i0; i < q->i1; i++) {
            if (((i - q->i0) & 63) == 0 && q->cancel && *q->cancel) { q->cancelled = 1; return; }
            perturb_row_world(q, i);
        }
        return;
    }
    int32_t W = q->W;
    const int32_t *faceid = q->faceid;
    const float *base = q->base, *h = q->h;
    float ks = q->ks, kt = q->kt, *out_world = q->out_world, *out_tangent = q->out_tangent;
    int32_t periodic = q->periodic;
    for (int32_t i = q->i0; i < q->i1; i++) {
        if (((i - q->i0) & 63) == 0 && q->cancel && *q->cancel) { q->cancelled = 1; return; }
        const float *hr = h + (size_t)i * W, *hu = i > 0 ? hr - W : NULL;
        for (int32_t j = 0; j < W; j++) {
            size_t pix = (size_t)i * W + j;
            float Nx = 0.0f, Ny = 0.0f, Nz = 1.0f, tx = 0.0f, ty = 0.0f, tz = 1.0f;
            if (faceid[pix] >= 0) {
                float nx = base[3 * pix], ny = base[3 * pix + 1], nz = base[3 * pix + 2];
                float hc = hr[j], hs = 0.0f, ht = 0.0f;
                int32_t jr = j + 1;
                if (jr >= W) jr = periodic ? 0 : -1;
                if (jr >= 0) hs = hr[jr] - hc;
                if (hu) ht = hu[j] - hc;
                if (!(hs == hs) || hs > 1e30f || hs < -1e30f) hs = 0.0f;
                if (!(ht == ht) || ht > 1e30f || ht < -1e30f) ht = 0.0f;
                hs *= ks; ht *= kt;
                /* eq. 4.10: n + k hs (n x (0, nz, -ny)) + k ht ((nz, 0, -nx) x n) */
                Nx = nx - hs * (ny * ny + nz * nz) + ht * (nx * ny);
                Ny = ny + hs * (nx * ny) - ht * (nx * nx + nz * nz);
                Nz = nz + hs * (nx * nz) + ht * (ny * nz);
                float r = rnorm3f(Nx, Ny, Nz);
                if (r > 0) { Nx *= r; Ny *= r; Nz *= r; } else { Nx = nx; Ny = ny; Nz = nz; }
                if (out_tangent) {
                    /* T along dP/ds = (nz, 0, -nx); B = n x T */
                    float Tx = nz, Ty = 0.0f, Tz = -nx;
                    float rt = rnorm3f(Tx, 0.0f, Tz);
                    if (rt > 0 && rt < 1e6f) { Tx *= rt; Tz *= rt; } else { Tx = 1.0f; Tz = 0.0f; }
                    float Bx = ny * Tz - nz * Ty, By = nz * Tx - nx * Tz, Bz = nx * Ty - ny * Tx;
                    tx = Nx * Tx + Ny * Ty + Nz * Tz;
                    ty = Nx * Bx + Ny * By + Nz * Bz;
                    tz = Nx * nx + Ny * ny + Nz * nz;
                }
            }
            if (out_world) { out_world[3 * pix] = Nx; out_world[3 * pix + 1] = Ny; out_world[3 * pix + 2] = Nz; }
            if (out_tangent) { out_tangent[3 * pix] = tx; out_tangent[3 * pix + 1] = ty; out_tangent[3 * pix + 2] = tz; }
        }
    }
}

int skv_perturb_normals(int32_t width, int32_t height, int32_t periodic, const int32_t *faceid,
                        const float *base, const float *h, double k_s, double k_t, float *out_world,
                        float *out_tangent, int threads, volatile int *cancel) {
    if (width <= 0 || height <= 0 || width > SKV_MAX_SIDE || height > SKV_MAX_SIDE || !faceid || !base || !h)
        return SKV_EINVAL;
    perturb_task t[2];
    t[0].W = width; t[0].H = height; t[0].periodic = periodic != 0; t[0].faceid = faceid; t[0].base = base;
    t[0].h = h; t[0].out_world = out_world; t[0].out_tangent = out_tangent;
    t[0].cancel = cancel; t[0].cancelled = 0;
    t[0].ks = isfinite(k_s) ? (float)clampd(k_s, -1e30, 1e30) : 0.0f;
    t[0].kt = isfinite(k_t) ? (float)clampd(k_t, -1e30, 1e30) : 0.0f;
    t[1] = t[0];
    t[0].i0 = 0; t[0].i1 = threads > 1 ? height / 2 : height;
    t[1].i0 = t[0].i1; t[1].i1 = height;
    run_pair(perturb_run, &t[0], threads > 1 ? &t[1] : NULL, threads);
    return t[0].cancelled || (threads > 1 && t[1].cancelled) ? SKV_ECANCELED : SKV_OK;
}

/* ------------------------------------------------------------------ gutters ---- */

int skv_gutter_sources(int32_t width, int32_t height, const int32_t *faceid, int32_t radius,
                       volatile int *cancel, int32_t *src) {
    if (width < 1 || height < 1 || width > SKV_MAX_SIDE || height > SKV_MAX_SIDE || !faceid || !src || radius < 0 ||
        radius > SKV_MAX_SIDE || (int64_t)width * height > INT32_MAX)
        return SKV_EINVAL;
    size_t W = (size_t)width, H = (size_t)height;
    int32_t *last = malloc(sizeof(int32_t) * W), *v = malloc(sizeof(int32_t) * W);
    double *z = malloc(sizeof(double) * (W + 1));
    int64_t *f = malloc(sizeof(int64_t) * W);
    if (!last || !v || !z || !f) { free(last); free(v); free(z); free(f); return SKV_ENOMEM; }
    int rc = SKV_OK;
    /* phase 1, per column: the nearest inside row within radius (rows above first on a tie), into src */
    for (size_t j = 0; j < W; j++) last[j] = -1;
    for (size_t i = 0; i < H; i++) {
        if ((i & 63) == 0 && cancel && *cancel) { rc = SKV_ECANCELED; goto out; }
        for (size_t j = 0; j < W; j++) {
            if (faceid[i * W + j] >= 0) last[j] = (int32_t)i;
            src[i * W + j] = last[j] >= 0 && (int64_t)i - last[j] <= radius ? last[j] : -1;
        }
    }
    for (size_t j = 0; j < W; j++) last[j] = -1;
    for (size_t ii = H; ii-- > 0;) {
        if ((ii & 63) == 0 && cancel && *cancel) { rc = SKV_ECANCELED; goto out; }
        for (size_t j = 0; j < W; j++) {
            if (faceid[ii * W + j] >= 0) last[j] = (int32_t)ii;
            int32_t *o = &src[ii * W + j];
            if (last[j] >= 0 && (int64_t)last[j] - (int64_t)ii <= radius &&
                (*o < 0 || (int64_t)last[j] - (int64_t)ii < (int64_t)ii - *o))
                *o = last[j];
        }
    }
    /* phase 2, per row: the lower envelope of the parabolas (p - q)^2 + f(q) over the columns q with a
     * row found (Felzenszwalb and Huttenlocher), then each outside texel's nearest source */
    int64_t r2 = (int64_t)radius * radius;
    for (size_t i = 0; i < H; i++) {
        if ((i & 63) == 0 && cancel && *cancel) { rc = SKV_ECANCELED; goto out; }
        int32_t *row = src + i * W;
        int32_t k = -1;
        for (size_t q = 0; q < W; q++) {
            last[q] = row[q];
            if (row[q] < 0) continue;
            int64_t dy = (int64_t)i - row[q];
            f[q] = dy * dy;
            double s = 0.0;
            while (k >= 0) {
                int32_t w = v[k];
                s = ((double)(f[q] + (int64_t)q * (int64_t)q) - (double)(f[w] + (int64_t)w * (int64_t)w)) /
                    (2.0 * ((double)q - (double)w));
                if (s > z[k]) break;
                k--;
            }
            k++;
            v[k] = (int32_t)q;
            z[k] = k == 0 ? -INFINITY : s;
        }
        int32_t e = 0;
        for (size_t p = 0; p < W; p++) {
            int32_t out_src = -1;
            if (k >= 0 && faceid[i * W + p] < 0) {
                while (e < k && z[e + 1] < (double)p) e++; /* at a tie the smaller column */
                int32_t q = v[e];
                int64_t dx = (int64_t)p - q, d2 = dx * dx + f[q];
                if (d2 <= r2) out_src = (int32_t)((size_t)last[q] * W + (size_t)q); /* < W H <= INT32_MAX */
            }
            row[p] = out_src;
        }
    }
out:
    free(last); free(v); free(z); free(f);
    if (rc != SKV_OK) for (size_t t = 0; t < W * H; t++) src[t] = -1;
    return rc;
}

/* skinviz surface furrows: the tracer (see surface.h; the mesh precompute and the face search are
 * in surface.c, the rasteriser in surface_raster.c).
 *
 * One furrow (sec. 3.3, on the surface): a point lives on a face as barycentric coordinates; the
 * direction is the field interpolated over the face and projected into its plane, turned by a
 * random angle of size f_angle; a step of f_length is walked in up to `substeps` sub-steps, as few as
 * turn by at most max_turn each, the heading turning by an equal part of the step's turn before each
 * (a curve of bounded curvature; a straight step is one piece). A sub-step
 * crosses edges by unfolding the heading over the shared edge. Each piece (a sub-step's part within
 * one face) is tested against the field's earlier segments: where the furrow's band first touches
 * another's (centre lines within the mean of the two widths) it ends there, so a meeting is always
 * an endpoint. Its own segments within a few widths of arc length are not tested (both halves of
 * a furrow share the arc-length parameter, +F half positive, -F half negative). */
#include "surface_internal.h"

#include <stdlib.h>
#include <string.h>

#define MAX_CROSSINGS 64  /* edge crossings per sub-step before giving up (a walk stuck at a vertex) */

static inline uint64_t rng_next(uint64_t *s) {
    uint64_t z = (*s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}
static inline double rng_unif(uint64_t *s) { return (double)(rng_next(s) >> 11) * (1.0 / 9007199254740992.0); }

typedef struct seg_t { double a[3], ab[3], abl2; } seg_t;

/* A segment in its face's bucket: what the contact and band tests read first (bounding sphere, half
 * width, half density, arc-length range), then the segment itself for the exact tests, and its
 * furrow; a segment in two faces has an entry in each. A bucket is a chain of chunks of BCHUNK
 * entries (newest chunk first), so a search reads a few contiguous blocks per face and nothing
 * elsewhere. */
typedef struct bent_t {
    double mid[3], half;
    double hw, hd;
    double arc_lo, arc_hi;
    seg_t s;
    int32_t furrow;
} bent_t;
#define BCHUNK 6
typedef struct bchunk_t { int32_t next, n; bent_t e[BCHUNK]; } bchunk_t; /* (the count beside the first entry) */

typedef struct raw_pt { double bary[3], pos[3], w, d; int32_t face; } raw_pt;
typedef struct half_t { int64_t start, count; int32_t furrow, end; } half_t;

typedef struct tracer {
    const skv_surf_mesh *m;
    const double *dir;
    const skv_surf_params *p;
    volatile int *cancel;
    face_search fs;
    int32_t *head;                       /* nf: each face's newest bucket chunk, -1 none */
    bchunk_t *chunks; int64_t nchunk, cchunk;
    int64_t nseg;
    raw_pt *pts; int64_t npt, cpt;
    half_t *halves; int64_t nhalf, chalf; /* of the furrow being traced (+F, then -F) */
    skv_surf_furrows *rec;               /* the finished furrows' records, appended furrow by furrow */
    int64_t crec_f, crec_p;              /* their capacities (furrows, points) */
    skv_drawer *drawer;                  /* NULL, or each finished furrow is handed to it */
    double hw_max, hd_max;
    /* The connected piece being traced: its bounding box (centre, half diagonal) and its faces' bucket
     * chunks (chunk0 on: allocated since its trace began). A search whose ball holds the whole box
     * reaches every face of the piece, so it reads those chunks instead of walking the faces (a mesh
     * small beside the furrows: a hand in metres read as millimetres). */
    double box_c[3], box_h;
    int64_t chunk0;
    uint64_t rng_angle;
    skv_surf_stats st;
    int err;
} tracer;

#define GROW(ptr, n, cap, type)                                                              \
    do {                                                                                     \
        if ((n) >= (cap)) {                                                                  \
            int64_t nc_ = (cap) ? 2 * (cap) : 1024;                                          \
            type *np_ = skv_big_grow((ptr), sizeof(type) * (size_t)(cap), sizeof(type) * (size_t)nc_); \
            if (!np_) { t->err = SKV_SURF_ENOMEM; return -1; }                               \
            (ptr) = np_; (cap) = nc_;                                                        \
        }                                                                                    \
    } while (0)

/* The point at barycentrics b of face f: sum_k b_k p_k (p_k its corners). */
static inline void bary_point(const skv_surf_mesh *m, int32_t f, const double b[3], double x[3]) {
    const double *P = m->fr + (size_t)f * FR_SIZE + FR_P;
    for (int c = 0; c < 3; c++) x[c] = b[0] * P[c] + b[1] * P[3 + c] + b[2] * P[6 + c];
}

/* A point of the half being traced, at (f, b); pos: its bary_point when the caller has it, else NULL. */
static int add_point(tracer *t, int32_t f, const double b[3], const double *pos, double w, double d) {
    GROW(t->pts, t->npt, t->cpt, raw_pt);
    raw_pt *q = &t->pts[t->npt++];
    memcpy(q->bary, b, sizeof q->bary);
    if (pos) memcpy(q->pos, pos, sizeof q->pos);
    else bary_point(t->m, f, b, q->pos);
    q->face = f; q->w = w; q->d = d;
    return 0;
}

static int bucket_add(tracer *t, int32_t f, const bent_t *e) {
    int32_t c = t->head[f];
    if (c < 0 || t->chunks[c].n == BCHUNK) {
        if (t->nchunk >= INT32_MAX) { t->err = SKV_SURF_ENOMEM; return -1; }
        GROW(t->chunks, t->nchunk, t->cchunk, bchunk_t);
        c = (int32_t)t->nchunk++;
        t->chunks[c].n = 0;
        t->chunks[c].next = t->head[f];
        t->head[f] = c;
    }
    t->chunks[c].e[t->chunks[c].n++] = *e;
    return 0;
}

static int add_seg(tracer *t, const double a[3], const double b[3], int32_t fa, int32_t fb, double hw, double hd,
                   double arc0, double arc1, int32_t furrow) {
    if (t->nseg >= INT32_MAX) { t->err = SKV_SURF_ENOMEM; return -1; }
    bent_t e;
    seg_t *s = &e.s;
    for (int c = 0; c < 3; c++) { s->a[c] = a[c]; s->ab[c] = b[c] - a[c]; }
    s->abl2 = dot3(s->ab, s->ab);
    for (int c = 0; c < 3; c++) e.mid[c] = a[c] + 0.5 * s->ab[c];
    e.half = 0.5 * sqrt(s->abl2);
    e.hw = hw; e.hd = hd;
    e.arc_lo = arc0 < arc1 ? arc0 : arc1;
    e.arc_hi = arc0 < arc1 ? arc1 : arc0;
    e.furrow = furrow;
    t->nseg++;
    if (hw > t->hw_max) t->hw_max = hw;
    if (hd > t->hd_max) t->hd_max = hd;
    if (bucket_add(t, fa, &e)) return -1;
    if (fb != fa && bucket_add(t, fb, &e)) return -1;
    return 0;
}

int skv_surf_whole_search = 1; /* (surface_internal.h) */

/* Does the ball about c of radius r hold the whole piece being traced, so that a face search from any
 * of its faces reaches all of them (every edge well within r of c, beyond rounding)? */
static inline int ball_holds_piece(const tracer *t, const double c[3], double r) {
    if (!(r > t->box_h) || !skv_surf_whole_search) return 0; /* (one comparison on a part of normal size) */
    double d[3];
    sub3(d, c, t->box_c);
    double tiny = 1e-12 * (fabs(c[0]) + fabs(c[1]) + fabs(c[2]) + fabs(t->box_c[0]) + fabs(t->box_c[1]) +
                           fabs(t->box_c[2]) + t->box_h);
    return sqrt(dot3(d, d)) + t->box_h <= r * (1.0 - 1e-9) - tiny;
}

static inline double dist_seg_seg(const double p[3], const double u[3], double uu, const seg_t *s) {
    return sqrt(dist2_seg_seg(p, u, uu, s->a, s->ab, s->abl2));
}

/* The candidate segment of bucket entry be for first_contact's piece [a, b] (u = b - a, uu = |u|^2, its
 * midpoint and half length, arc range lo_arc..hi_arc): lowers *best to the first parameter at which
 * the piece comes within contact of it; returns 1 when that is at 0 (the piece starts in contact).
 * The result of first_contact is the least over its candidates, in any order. */
static SKV_HOT_INLINE int entry_contact(const bent_t *be, const double a[3], const double b[3], const double u[3],
                                        double uu, const double mid[3], double half, double lo_arc, double hi_arc,
                                        double hw, int32_t furrow, double excl, double eps, double *best) {
    double R = hw + be->hw;
    if (R < eps) R = eps;
    double dm[3], lim = R + half + be->half;
    sub3(dm, mid, be->mid);
    if (dot3(dm, dm) > lim * lim) return 0; /* most entries end here */
    if (be->furrow == furrow) {
        double gap = be->arc_lo > hi_arc ? be->arc_lo - hi_arc : (lo_arc > be->arc_hi ? lo_arc - be->arc_hi : 0.0);
        if (gap < excl) return 0;
    }
    const seg_t *s = &be->s;
    if (dist_seg_seg(a, u, uu, s) > R) return 0;
    /* d(t) is convex: bisect for the first t with d(t) <= R */
    if (sqrt(dist2_point_seg(a, s->a, s->ab, s->abl2)) <= R) return 1;
    double lo = 0.0, hi = 1.0;
    double pb[3];
    if (sqrt(dist2_point_seg(b, s->a, s->ab, s->abl2)) > R) { /* minimum inside: find it first */
        double l = 0.0, h = 1.0;
        for (int it = 0; it < 48; it++) {
            double m1 = l + (h - l) / 3, m2 = h - (h - l) / 3, p1[3], p2[3];
            for (int c = 0; c < 3; c++) { p1[c] = a[c] + m1 * u[c]; p2[c] = a[c] + m2 * u[c]; }
            if (dist2_point_seg(p1, s->a, s->ab, s->abl2) < dist2_point_seg(p2, s->a, s->ab, s->abl2)) h = m2;
            else l = m1;
        }
        hi = 0.5 * (l + h);
        for (int c = 0; c < 3; c++) pb[c] = a[c] + hi * u[c];
        if (sqrt(dist2_point_seg(pb, s->a, s->ab, s->abl2)) > R) return 0; /* grazing within rounding */
    }
    if (*best < hi) { /* d is convex and d(0) > R: no earlier contact than *best unless d(*best) <= R */
        for (int c = 0; c < 3; c++) pb[c] = a[c] + *best * u[c];
        if (sqrt(dist2_point_seg(pb, s->a, s->ab, s->abl2)) > R) return 0;
    }
    for (int it = 0; it < 50; it++) {
        double mdl = 0.5 * (lo + hi);
        for (int c = 0; c < 3; c++) pb[c] = a[c] + mdl * u[c];
        if (sqrt(dist2_point_seg(pb, s->a, s->ab, s->abl2)) <= R) hi = mdl;
        else lo = mdl;
    }
    if (hi < *best) *best = hi;
    return 0;
}

/* First parameter in [0, 1] at which the piece [a, b] (in face f, arc a_lo..a_hi) comes within contact
 * of an earlier segment of the field; > 1 when none. */
static double first_contact(tracer *t, int32_t f, const double a[3], const double b[3], double arc_a, double arc_b,
                            double hw, int32_t furrow, double excl, double eps) {
    double u[3], mid[3];
    sub3(u, b, a);
    double uu = dot3(u, u), half = 0.5 * sqrt(uu);
    for (int c = 0; c < 3; c++) mid[c] = a[c] + 0.5 * u[c];
    double reach = half + hw + t->hw_max + eps;
    double lo_arc = arc_a < arc_b ? arc_a : arc_b, hi_arc = arc_a < arc_b ? arc_b : arc_a;
    double best = 2.0;
    if (ball_holds_piece(t, mid, reach)) { /* every bucket of the piece */
        for (int64_t ch = t->chunk0; ch < t->nchunk; ch++)
            for (int32_t ei = 0; ei < t->chunks[ch].n; ei++)
                if (entry_contact(&t->chunks[ch].e[ei], a, b, u, uu, mid, half, lo_arc, hi_arc, hw, furrow, excl, eps,
                                  &best))
                    return 0.0;
        return best;
    }
    int32_t nq = gather_faces(t->m, &t->fs, f, mid, reach);
    for (int32_t qi = 0; qi < nq; qi++)
        for (int32_t ch = t->head[t->fs.queue[qi]]; ch >= 0; ch = t->chunks[ch].next)
            for (int32_t ei = 0; ei < t->chunks[ch].n; ei++)
                if (entry_contact(&t->chunks[ch].e[ei], a, b, u, uu, mid, half, lo_arc, hi_arc, hw, furrow, excl, eps,
                                  &best))
                    return 0.0;
    return best;
}

/* Is p within half the density of the segment of bucket entry e? Its bounding sphere first (a
 * distance from below, with a margin over rounding), then the exact test. */
static inline int band_hit(const bent_t *e, const double p[3], double tiny) {
    double dm[3], lim = (e->half + e->hd) * (1.0 + 1e-9) + tiny;
    sub3(dm, p, e->mid);
    if (dot3(dm, dm) > lim * lim) return 0;
    const seg_t *s = &e->s;
    return dist2_point_seg(p, s->a, s->ab, s->abl2) <= e->hd * e->hd;
}

/* Is a seed at p (face f) inside B (within half the density of an earlier segment)? The faces within
 * the widest half density are read as the search reaches them, the seed's own first (where most
 * hits are), and the search stops at the first hit. */
static int in_band(tracer *t, int32_t f, const double p[3]) {
    double tiny = 1e-12 * (fabs(p[0]) + fabs(p[1]) + fabs(p[2]));
    if (ball_holds_piece(t, p, t->hd_max)) { /* every bucket of the piece */
        for (int64_t ch = t->chunk0; ch < t->nchunk; ch++)
            for (int32_t ei = 0; ei < t->chunks[ch].n; ei++)
                if (band_hit(&t->chunks[ch].e[ei], p, tiny)) return 1;
        return 0;
    }
    int32_t qt = gather_begin(t->m, &t->fs, f);
    for (int32_t qi = 0; qi < qt; qi++) {
        int32_t g = t->fs.queue[qi];
        for (int32_t ch = t->head[g]; ch >= 0; ch = t->chunks[ch].next)
            for (int32_t ei = 0; ei < t->chunks[ch].n; ei++)
                if (band_hit(&t->chunks[ch].e[ei], p, tiny)) return 1;
        qt = gather_expand(t->m, &t->fs, g, p, t->hd_max, qt);
    }
    return 0;
}

/* The field at (f, b), projected into the face plane; returns |d| (0 when undefined). */
static double field_at(const tracer *t, int32_t f, const double b[3], double d[3]) {
    const int32_t *tri = t->m->F + 3 * (size_t)f;
    const double *n = t->m->fr + (size_t)f * FR_SIZE + FR_N;
    d[0] = d[1] = d[2] = 0.0;
    for (int k = 0; k < 3; k++)
        for (int c = 0; c < 3; c++) d[c] += b[k] * t->dir[3 * (size_t)tri[k] + c];
    double dn = dot3(d, n);
    for (int c = 0; c < 3; c++) d[c] -= dn * n[c];
    double x = sqrt(dot3(d, d));
    if (!isfinite(x) || x < 1e-12) return 0.0;
    return x;
}

static double draw_angle(tracer *t, double a) {
    double u = rng_unif(&t->rng_angle);
    switch (t->p->angle_dist) {
    case SKV_ANGLE_UNIFORM_FULL: return a * (2.0 * u - 1.0);
    case SKV_ANGLE_NORMAL: {
        double v = rng_unif(&t->rng_angle);
        double g = sqrt(-2.0 * log(1.0 - u)) * cos(6.283185307179586 * v) * 0.5 * a;
        return g > 3.141592653589793 ? 3.141592653589793 : (g < -3.141592653589793 ? -3.141592653589793 : g);
    }
    case SKV_ANGLE_SIGN: return u < 0.5 ? -a : a;
    default: return a * (u - 0.5);
    }
}

/* h turned by the angle of cosine c and sine s about n, renormalised. */
static inline void rotate_cs(double h[3], const double n[3], double c, double s) {
    double nh[3];
    cross3(nh, n, h);
    for (int k = 0; k < 3; k++) h[k] = c * h[k] + s * nh[k];
    double l = sqrt(dot3(h, h));
    if (l > 0) for (int k = 0; k < 3; k++) h[k] /= l;
}

static inline void rotate_in_plane(double h[3], const double n[3], double phi) { rotate_cs(h, n, cos(phi), sin(phi)); }

/* Cross edge k of face *f into its neighbour: barycentrics and heading carried over. */
static int cross_edge(const skv_surf_mesh *m, int32_t *f, int k, double b[3], double h[3]) {
    int32_t g = m->nb[3 * (size_t)*f + k];
    if (g < 0) return 0;
    const int32_t *tf = m->F + 3 * (size_t)*f, *tg = m->F + 3 * (size_t)g;
    int ia = (k + 1) % 3, ib = (k + 2) % 3;
    double wa = b[ia], wb = b[ib], sw = wa + wb;
    if (!(sw > 0)) { wa = wb = 0.5; sw = 1.0; }
    wa /= sw; wb /= sw;
    const double *P = m->fr + (size_t)*f * FR_SIZE + FR_P; /* the corners, in the faces' frames */
    const double *pa = P + 3 * ia, *pb = P + 3 * ib, *pk = P + 3 * k;
    int kg = m->nbe[3 * (size_t)*f + k];
    const double *pg = m->fr + (size_t)g * FR_SIZE + FR_P + 3 * kg;
    double e[3], po[3], pn[3], dk[3], dg[3];
    sub3(e, pb, pa);
    double el = sqrt(dot3(e, e));
    for (int c = 0; c < 3; c++) e[c] /= el;
    cross3(po, m->fr + (size_t)*f * FR_SIZE + FR_N, e);
    sub3(dk, pk, pa);
    if (dot3(po, dk) > 0) for (int c = 0; c < 3; c++) po[c] = -po[c];
    cross3(pn, m->fr + (size_t)g * FR_SIZE + FR_N, e);
    sub3(dg, pg, pa);
    if (dot3(pn, dg) < 0) for (int c = 0; c < 3; c++) pn[c] = -pn[c];
    double he = dot3(h, e), hp = dot3(h, po);
    if (hp < 1e-9) hp = 1e-9;
    double l = 0.0;
    for (int c = 0; c < 3; c++) { h[c] = he * e[c] + hp * pn[c]; l += h[c] * h[c]; }
    l = sqrt(l);
    for (int c = 0; c < 3; c++) h[c] /= l;
    double nbary[3] = {0, 0, 0};
    for (int j = 0; j < 3; j++) {
        if (tg[j] == tf[ia]) nbary[j] = wa;
        else if (tg[j] == tf[ib]) nbary[j] = wb;
    }
    memcpy(b, nbary, sizeof nbary);
    *f = g;
    return 1;
}

#define CHECK_CANCEL(t) do { if ((t)->cancel && *(t)->cancel) { (t)->err = SKV_SURF_ECANCEL; return -1; } } while (0)

/* Trace one half from (f, b) along sign * field. h0 NULL: its first heading is its first step's
 * direction (stored in h1 when h1 is not NULL); else it starts heading along h0 (the other half's
 * first heading, reversed: the furrow does not kink at its seed) and turns from there. Returns 0, or
 * -1 on error/cancel (t->err). */
static int trace_half(tracer *t, int32_t f, const double b0[3], double sign, int32_t furrow, const double *h0,
                      double *h1) {
    const skv_surf_params *p = t->p;
    const skv_surf_mesh *m = t->m;
    half_t hr = {t->npt, 0, furrow, SKV_SURF_END_LIMIT};
    double b[3] = {b0[0], b0[1], b0[2]}, h[3] = {0, 0, 0};
    int have_h = h0 != NULL;
    if (h0) memcpy(h, h0, sizeof h);
    int64_t nlim = INT64_MAX;
    double arc = 0.0;
    if (add_point(t, f, b, NULL, 0.0, 0.0)) return -1;
    int end = SKV_SURF_END_LIMIT;
    for (int32_t step = 0; step < p->max_steps; step++) {
        CHECK_CANCEL(t);
        double d[3], x = field_at(t, f, b, d);
        if (x <= 0.0) { end = SKV_SURF_END_NODIR; break; }
        double xc = x > 2.0 ? 2.0 : x;
        double L = p->length0 + p->length1 * xc, w = p->width0 + p->width1 * xc;
        double den = p->density0 + p->density1 * xc;
        double dep = p->depth0 + p->depth1 * xc + p->depth2 * xc * xc;
        double flim = floor(p->limit0 + p->limit1 * xc);
        w = w > 0 ? w : 0.0;
        dep = dep > 0 ? (dep < 1 ? dep : 1.0) : 0.0;
        double hw = 0.5 * w, hd = 0.5 * (den > 0 ? den : 0.0);
        t->pts[t->npt - 1].w = w; t->pts[t->npt - 1].d = dep;
        const double *n = m->fr + (size_t)f * FR_SIZE + FR_N;
        double tg[3];
        for (int c = 0; c < 3; c++) tg[c] = sign * d[c] / x;
        rotate_in_plane(tg, n, draw_angle(t, p->angle0 + p->angle1 * xc));
        double delta = 0.0;
        if (!have_h) {
            memcpy(h, tg, sizeof h);
            have_h = 1;
            if (h1) memcpy(h1, tg, sizeof h);
        }
        else {
            double hx[3];
            cross3(hx, h, tg);
            delta = atan2(dot3(n, hx), dot3(h, tg));
        }
        int32_t nsub = p->substeps; /* the fewest sub-steps that turn by at most max_turn each */
        if (p->max_turn > 0.0) {
            double q = ceil(fabs(delta) / p->max_turn);
            if (q < nsub) nsub = q < 1.0 ? 1 : (int32_t)q;
        }
        double sub = L / nsub, excl = 4.0 * (hw + t->hw_max) + 2.0 * sub, eps = 1e-6 * L;
        t->st.steps++;
        double dphi = delta / nsub, cphi = cos(dphi), sphi = sin(dphi);
        for (int32_t si = 0; si < nsub; si++) {
            rotate_cs(h, m->fr + (size_t)f * FR_SIZE + FR_N, cphi, sphi);
            double rem = sub;
            for (int cr = 0; rem > 0.0; cr++) {
                if (cr >= MAX_CROSSINGS) { end = SKV_SURF_END_BORDER; goto done; }
                const double *g = m->fr + (size_t)f * FR_SIZE + FR_G;
                double db[3], texit = INFINITY;
                int kexit = -1;
                for (int k = 0; k < 3; k++) {
                    db[k] = dot3(h, g + 3 * k);
                    if (db[k] < 0) {
                        double tk = (b[k] > 0 ? b[k] : 0.0) / -db[k];
                        if (tk < texit) { texit = tk; kexit = k; }
                    }
                }
                if (kexit < 0) { end = SKV_SURF_END_BORDER; goto done; }
                double tm = texit < rem ? texit : rem, nbr[3], a3[3], e3[3];
                for (int k = 0; k < 3; k++) { nbr[k] = b[k] + tm * db[k]; if (nbr[k] < 0) nbr[k] = 0; }
                if (texit < rem) nbr[kexit] = 0.0;
                double sn = nbr[0] + nbr[1] + nbr[2];
                for (int k = 0; k < 3; k++) nbr[k] /= sn;
                memcpy(a3, t->pts[t->npt - 1].pos, sizeof a3);
                bary_point(m, f, nbr, e3);
                double plen = sqrt((e3[0] - a3[0]) * (e3[0] - a3[0]) + (e3[1] - a3[1]) * (e3[1] - a3[1]) +
                                   (e3[2] - a3[2]) * (e3[2] - a3[2]));
                double arc2 = arc + sign * plen;
                double tc = first_contact(t, f, a3, e3, arc, arc2, hw, furrow, excl, eps);
                if (tc <= 1.0) {
                    for (int k = 0; k < 3; k++) b[k] = b[k] + tc * (nbr[k] - b[k]);
                    if (add_point(t, f, b, NULL, w, dep)) return -1;
                    if (add_seg(t, a3, t->pts[t->npt - 1].pos, t->pts[t->npt - 2].face, f, hw, hd, arc,
                                arc + sign * tc * plen, furrow)) return -1;
                    end = SKV_SURF_END_FURROW;
                    goto done;
                }
                memcpy(b, nbr, sizeof b);
                int32_t f_prev = f, fa = t->pts[t->npt - 1].face;
                int crossing = texit < rem;
                if (crossing && !cross_edge(m, &f, kexit, b, h)) {
                    if (add_point(t, f, b, e3, w, dep)) return -1;
                    if (add_seg(t, a3, e3, fa, f, hw, hd, arc, arc2, furrow)) return -1;
                    end = SKV_SURF_END_BORDER;
                    goto done;
                }
                /* (after a crossing, the point in the new face's barycentrics) */
                if (add_point(t, f, b, crossing ? NULL : e3, w, dep)) return -1;
                if (add_seg(t, a3, e3, fa, f_prev, hw, hd, arc, arc2, furrow)) return -1;
                arc = arc2;
                rem -= tm;
                if (!crossing) break;
            }
        }
        if (nlim <= 0) { end = SKV_SURF_END_LIMIT; break; }
        int64_t fl = flim < -1e18 ? INT64_MIN / 2 : (flim > 1e18 ? INT64_MAX / 2 : (int64_t)flim);
        nlim = (nlim < fl ? nlim : fl) - 1;
        if (nlim < 0) { end = SKV_SURF_END_LIMIT; break; }
        if (step + 1 == p->max_steps) end = SKV_SURF_END_LIMIT;
    }
done:
    hr.count = t->npt - hr.start;
    hr.end = end;
    if (hr.count >= 2) t->pts[t->npt - 1].w = t->pts[t->npt - 2].w, t->pts[t->npt - 1].d = t->pts[t->npt - 2].d;
    switch (end) {
    case SKV_SURF_END_FURROW: t->st.end_furrow++; break;
    case SKV_SURF_END_BORDER: t->st.end_border++; break;
    case SKV_SURF_END_NODIR: t->st.end_nodir++; break;
    default: t->st.end_limit++; break;
    }
    GROW(t->halves, t->nhalf, t->chalf, half_t);
    t->halves[t->nhalf++] = hr;
    return 0;
}

void skv_surf_furrows_free(skv_surf_furrows *f) {
    if (!f) return;
    free(f->start); free(f->ends); free(f->seed_point); free(f->face); free(f->bary); free(f->pos);
    free(f->width); free(f->depth);
    free(f);
}

/* Room in t->rec for one more furrow of np points (capacities doubled as needed). */
static int rec_reserve(tracer *t, int64_t np) {
    skv_surf_furrows *r = t->rec;
    if (r->n_furrows + 1 >= t->crec_f) {
        int64_t c = 2 * t->crec_f + 16;
        int64_t *st = realloc(r->start, sizeof(int64_t) * (size_t)(c + 1));
        if (st) r->start = st;
        int32_t *en = st ? realloc(r->ends, sizeof(int32_t) * 2 * (size_t)c) : NULL;
        if (en) r->ends = en;
        int64_t *sp = en ? realloc(r->seed_point, sizeof(int64_t) * (size_t)c) : NULL;
        if (!sp) { t->err = SKV_SURF_ENOMEM; return -1; }
        r->seed_point = sp;
        t->crec_f = c;
    }
    if (r->n_points + np > t->crec_p) {
        int64_t c = 2 * t->crec_p > r->n_points + np ? 2 * t->crec_p : r->n_points + np;
        size_t so = (size_t)t->crec_p, sc = (size_t)c;
        int32_t *fa = skv_big_grow(r->face, sizeof(int32_t) * so, sizeof(int32_t) * sc);
        if (fa) r->face = fa;
        double *by = fa ? skv_big_grow(r->bary, sizeof(double) * 3 * so, sizeof(double) * 3 * sc) : NULL;
        if (by) r->bary = by;
        double *po = by ? skv_big_grow(r->pos, sizeof(double) * 3 * so, sizeof(double) * 3 * sc) : NULL;
        if (po) r->pos = po;
        double *wi = po ? skv_big_grow(r->width, sizeof(double) * so, sizeof(double) * sc) : NULL;
        if (wi) r->width = wi;
        double *de = wi ? skv_big_grow(r->depth, sizeof(double) * so, sizeof(double) * sc) : NULL;
        if (!de) { t->err = SKV_SURF_ENOMEM; return -1; }
        r->depth = de;
        t->crec_p = c;
    }
    return 0;
}

/* The furrow just traced (its +F and -F halves) appended to the records, from its -F end through the
 * seed to its +F end, and handed to the drawer; its raw points are then let go. */
static int join_furrow(tracer *t) {
    const half_t *hp = &t->halves[0], *hm = &t->halves[1];
    int64_t np = hp->count + hm->count - 1;
    if (rec_reserve(t, np)) return -1;
    skv_surf_furrows *r = t->rec;
    int64_t k = r->n_furrows, o = r->n_points, o0 = o;
    r->start[k] = o;
    r->ends[2 * k] = hm->end;
    r->ends[2 * k + 1] = hp->end;
    r->seed_point[k] = hm->count - 1;
    for (int64_t i = hm->count - 1; i >= 0; i--) { /* -F half reversed: segment j takes point j+1's step */
        const raw_pt *q = &t->pts[hm->start + i];
        const raw_pt *qs = &t->pts[hm->start + (i > 0 ? i - 1 : 0)];
        if (i == 0) qs = &t->pts[hp->start]; /* the seed starts the +F half's first segment */
        r->face[o] = q->face;
        memcpy(r->bary + 3 * o, q->bary, sizeof q->bary);
        memcpy(r->pos + 3 * o, q->pos, sizeof q->pos);
        r->width[o] = qs->w; r->depth[o] = qs->d;
        o++;
    }
    for (int64_t i = 1; i < hp->count; i++) {
        const raw_pt *q = &t->pts[hp->start + i];
        r->face[o] = q->face;
        memcpy(r->bary + 3 * o, q->bary, sizeof q->bary);
        memcpy(r->pos + 3 * o, q->pos, sizeof q->pos);
        r->width[o] = q->w; r->depth[o] = q->d;
        o++;
    }
    r->n_furrows = k + 1;
    r->n_points = o;
    r->start[k + 1] = o;
    t->npt = 0;
    t->nhalf = 0;
    if (t->drawer && skv_drawer_push(t->drawer, o - o0, r->pos + 3 * o0, r->width + o0, r->depth + o0, r->face + o0)) {
        t->err = SKV_SURF_ENOMEM;
        return -1;
    }
    return 0;
}

static int try_seed(tracer *t, int32_t f, const double b[3], int32_t *nfur) {
    CHECK_CANCEL(t);
    double p3[3], d[3];
    bary_point(t->m, f, b, p3);
    t->st.seeds_tested++;
    if (in_band(t, f, p3)) { t->st.seeds_blocked++; return 0; } /* (most seeds: the field is not read) */
    if (field_at(t, f, b, d) <= 0.0) return 0;
    int32_t id = (*nfur)++;
    double h1[3] = {0.0, 0.0, 0.0};
    if (trace_half(t, f, b, 1.0, id, NULL, h1)) return -1;
    double h0[3] = {-h1[0], -h1[1], -h1[2]};
    if (trace_half(t, f, b, -1.0, id, dot3(h1, h1) > 0.0 ? h0 : NULL, NULL)) return -1;
    return join_furrow(t);
}

static uint64_t mix_seed(uint64_t seed, uint64_t a, uint64_t b) {
    uint64_t s = seed ^ (a * 0xD1B54A32D192ED03ull) ^ (b * 0xABC98388FB8FAC03ull);
    rng_next(&s);
    return s;
}

/* A random seed: a face drawn by area (cdf: the n faces' cumulative areas) and a point uniform in it.
 * The seeds are drawn SEED_BLOCK at a time, from the same stream in the same order, and each block
 * is tried in the mesh's order of their faces (then in the order drawn): a sweep over the surface, as
 * the centroids are tried, so that a seed's face and its buckets are mostly in the cache after the
 * seeds before it, and a furrow it starts lies near the last one. The seeds SEED_AHEAD ahead have
 * their face's frame, neighbours and bucket head asked for, and half as far ahead their bucket's
 * first chunk (once the head is in). */
#define SEED_BLOCK 65536
#define SEED_AHEAD 8
typedef struct seed_t { double b[3]; int32_t f; } seed_t;

/* guide[k] (k < n): the first face whose cumulative area passes k area / n, so that a draw starts its
 * search there (a step or two, where a bisection of the cdf takes log2 n unpredictable ones). */
static void seed_guide(const double *cdf, int32_t n, double area, int32_t *guide) {
    int32_t j = 0;
    for (int32_t k = 0; k < n; k++) {
        double thr = area * ((double)k / (double)n);
        while (j < n - 1 && !(cdf[j] > thr)) j++;
        guide[k] = j;
    }
}

static void draw_seed(uint64_t *rng, const int32_t *faces, const double *cdf, const int32_t *guide, int32_t n,
                      double area, seed_t *q) {
    double u = rng_unif(rng) * area, r1 = rng_unif(rng), r2 = rng_unif(rng);
    /* the first face whose cumulative area passes u (the last if none does), from the guide's start */
    double g = u / area * (double)n;
    int32_t lo = g >= 0.0 && g < (double)n ? guide[(int32_t)g] : n - 1;
    while (lo > 0 && cdf[lo - 1] > u) lo--;
    while (lo < n - 1 && !(cdf[lo] > u)) lo++;
    double sq = sqrt(r1);
    q->f = faces[lo];
    q->b[0] = 1.0 - sq; q->b[1] = sq * (1.0 - r2); q->b[2] = sq * r2;
}

/* The n seeds of in stably sorted by face into out (tmp: n more; cnt: 65537 counts), by 16-bit digits
 * of the face number (one pass below 65536 faces). Returns the sorted array (out or tmp). */
static seed_t *sort_seeds(const seed_t *in, seed_t *out, seed_t *tmp, int64_t n, int32_t nf, int64_t *cnt) {
    const seed_t *src = in;
    seed_t *dst = out;
    for (int shift = 0; shift == 0 || (shift < 32 && (nf - 1) >> shift); shift += 16) {
        memset(cnt, 0, sizeof(int64_t) * 65537);
        for (int64_t k = 0; k < n; k++) cnt[(((uint32_t)src[k].f >> shift) & 0xffff) + 1]++;
        for (int d = 0; d < 65536; d++) cnt[d + 1] += cnt[d];
        for (int64_t k = 0; k < n; k++) dst[cnt[((uint32_t)src[k].f >> shift) & 0xffff]++] = src[k];
        src = dst;
        dst = dst == out ? tmp : out;
    }
    return (seed_t *)src;
}

static void ask_seed(const tracer *t, const seed_t *q) {
    const char *fr = (const char *)(t->m->fr + (size_t)q->f * FR_SIZE);
    for (int l = 0; l < (int)(FR_SIZE * sizeof(double)); l += 64) SKV_PREFETCH(fr + l);
    SKV_PREFETCH(&t->m->nb[3 * (size_t)q->f]);
    SKV_PREFETCH(&t->head[q->f]);
}

static void tracer_free(tracer *t) {
    face_search_free(&t->fs);
    free(t->head); free(t->chunks); free(t->pts); free(t->halves);
    skv_surf_furrows_free(t->rec);
}

/* First capacities of the growing arrays from the expected furrow length (area over spacing; about
 * 1.6 x what the bundled parts use), so that they rarely grow (a copy each time); capped, they grow
 * as needed beyond. Pages never written are never touched. The raw points hold one furrow. */
static int presize(tracer *t) {
    const skv_surf_mesh *m = t->m;
    const skv_surf_params *p = t->p;
    double area = 0.0;
    for (int32_t f = 0; f < m->nf; f++) area += m->fr[(size_t)f * FR_SIZE + FR_A];
    double den = p->density0 + p->density1, len = p->length0 + p->length1;
    double pts = den > 0 && len > 0 ? 2.0 * area / (0.5 * den) * (p->substeps / len) + 2.0 * m->nf : 0.0;
    int64_t n = !(pts < 524288.0) ? 524288 : (pts > 4096 ? (int64_t)pts : 4096);
    t->cpt = 4096;
    t->cchunk = n / 4 + m->nf / 3 + 1;
    t->pts = malloc(sizeof(raw_pt) * (size_t)t->cpt);
    t->chunks = skv_big_alloc(sizeof(bchunk_t) * (size_t)t->cchunk);
    skv_surf_furrows *r = t->rec = calloc(1, sizeof *r);
    if (!t->pts || !t->chunks || !r) return -1;
    t->crec_f = n / 32 + 16;
    t->crec_p = n;
    r->start = malloc(sizeof(int64_t) * (size_t)(t->crec_f + 1));
    r->ends = malloc(sizeof(int32_t) * 2 * (size_t)t->crec_f);
    r->seed_point = malloc(sizeof(int64_t) * (size_t)t->crec_f);
    r->face = skv_big_alloc(sizeof(int32_t) * (size_t)n);
    r->bary = skv_big_alloc(sizeof(double) * 3 * (size_t)n);
    r->pos = skv_big_alloc(sizeof(double) * 3 * (size_t)n);
    r->width = skv_big_alloc(sizeof(double) * (size_t)n);
    r->depth = skv_big_alloc(sizeof(double) * (size_t)n);
    if (!r->start || !r->ends || !r->seed_point || !r->face || !r->bary || !r->pos || !r->width || !r->depth) return -1;
    r->start[0] = 0;
    return 0;
}

/* The trace of skv_surf_trace, each finished furrow handed to drawer (may be NULL) as well. */
static int trace_run(const skv_surf_mesh *m, const double *d, uint64_t seed, const skv_surf_params *p,
                     volatile int *cancel, skv_drawer *drawer, skv_surf_furrows **out) {
    tracer t;
    memset(&t, 0, sizeof t);
    t.m = m; t.dir = d; t.p = p; t.cancel = cancel; t.drawer = drawer;
    size_t snf = m->nf > 0 ? (size_t)m->nf : 1;
    int32_t maxc = 0;
    for (int32_t c = 0; c < m->ncomp; c++)
        if (m->comp_start[c + 1] - m->comp_start[c] > maxc) maxc = m->comp_start[c + 1] - m->comp_start[c];
    double *cdf = malloc(sizeof(double) * (size_t)(maxc ? maxc : 1));
    int32_t *guide = malloc(sizeof(int32_t) * (size_t)(maxc ? maxc : 1));
    seed_t *sd = NULL; /* a block of seeds, and twice as many to sort it (csd each) */
    int64_t csd = 0, *cnt = malloc(sizeof(int64_t) * 65537);
    t.head = malloc(sizeof(int32_t) * snf);
    if (!cdf || !guide || !cnt || !t.head || face_search_init(&t.fs, m->nf) != SKV_SURF_OK) {
        free(cdf); free(guide); free(sd); free(cnt); tracer_free(&t);
        return SKV_SURF_ENOMEM;
    }
    for (size_t i = 0; i < snf; i++) t.head[i] = -1;
    if (presize(&t)) { free(cdf); free(guide); free(sd); free(cnt); tracer_free(&t); return SKV_SURF_ENOMEM; }
    int32_t nfur = 0;
    for (int32_t c = 0; c < m->ncomp && !t.err; c++) {
        /* each connected piece has its own streams, keyed by the seed and the piece's size only, so
         * a piece's pattern does not depend on what else is in the mesh */
        const int32_t *faces = m->comp_faces + m->comp_start[c];
        int32_t n = m->comp_start[c + 1] - m->comp_start[c];
        memcpy(t.box_c, m->comp_box + 4 * (size_t)c, sizeof t.box_c);
        t.box_h = m->comp_box[4 * (size_t)c + 3];
        t.chunk0 = t.nchunk;
        t.rng_angle = mix_seed(seed, (uint64_t)n, 1);
        uint64_t rng_seed = mix_seed(seed, (uint64_t)n, 2);
        static const double third[3] = {1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0};
        if (p->centroids) /* in the mesh's order: each furrow starts near the last (their faces in the cache) */
            for (int32_t i = 0; i < n && !t.err; i++)
                if (try_seed(&t, faces[i], third, &nfur)) break;
        double area = 0.0;
        for (int32_t i = 0; i < n; i++) { area += m->fr[(size_t)faces[i] * FR_SIZE + FR_A]; cdf[i] = area; }
        double ns = ceil(p->seed_density * area);
        int64_t nseeds = ns > 0 && ns <= SKV_SURF_MAX_SEEDS ? (int64_t)ns : 0;
        if (nseeds) seed_guide(cdf, n, area, guide);
        for (int64_t s0 = 0; s0 < nseeds && !t.err; s0 += SEED_BLOCK) {
            int64_t nb = nseeds - s0 < SEED_BLOCK ? nseeds - s0 : SEED_BLOCK;
            if (nb > csd) {
                free(sd);
                sd = malloc(sizeof(seed_t) * 3 * (size_t)nb);
                csd = sd ? nb : 0;
                if (!sd) { t.err = SKV_SURF_ENOMEM; break; }
            }
            for (int64_t k = 0; k < nb; k++) draw_seed(&rng_seed, faces, cdf, guide, n, area, &sd[k]);
            const seed_t *q = sort_seeds(sd, sd + csd, sd + 2 * csd, nb, m->nf, cnt);
            for (int64_t k = 0; k < nb && !t.err; k++) {
                if (k + SEED_AHEAD < nb) ask_seed(&t, &q[k + SEED_AHEAD]);
                if (k + SEED_AHEAD / 2 < nb) {
                    int32_t ch = t.head[q[k + SEED_AHEAD / 2].f];
                    if (ch >= 0) for (int l = 0; l < 128; l += 64) SKV_PREFETCH((const char *)&t.chunks[ch] + l);
                }
                if (try_seed(&t, q[k].f, q[k].b, &nfur)) break;
            }
        }
    }
    free(cdf); free(guide); free(sd); free(cnt);
    if (t.err) { tracer_free(&t); return t.err; }
    skv_surf_furrows *r = t.rec;
    t.rec = NULL;
    for (int64_t i = 0; i < r->n_points; i++) /* the caller's numbers */
        if (r->face[i] >= 0 && r->face[i] < m->nf) r->face[i] = m->ext[r->face[i]];
    r->stats = t.st;
    r->stats.furrows = r->n_furrows;
    r->stats.points = r->n_points;
    tracer_free(&t);
    *out = r;
    return SKV_SURF_OK;
}

/* The arguments of a trace: SKV_SURF_OK or why they are refused (*out cleared). */
static int trace_args(const skv_surf_mesh *m, const double *d, const skv_surf_params *p, skv_surf_furrows **out) {
    if (!out) return SKV_SURF_EINVAL;
    *out = NULL;
    if (!m || !p || (m->nv > 0 && !d)) return SKV_SURF_EINVAL;
    return skv_surf_check_params(m, p);
}

int skv_surf_trace(const skv_surf_mesh *m, const double *d, uint64_t seed, const skv_surf_params *p,
                   volatile int *cancel, skv_surf_furrows **out) {
    int rc = trace_args(m, d, p, out);
    return rc != SKV_SURF_OK ? rc : trace_run(m, d, seed, p, cancel, NULL, out);
}

int skv_surf_trace_draw(const skv_surf_mesh *m, const double *d, uint64_t seed, const skv_surf_params *p,
                        const skv_surf_layout *lay, int32_t profile, int threads, volatile int *cancel,
                        skv_surf_furrows **out, float *height) {
    int rc = trace_args(m, d, p, out);
    if (rc != SKV_SURF_OK) return rc;
    if (threads < 2) { /* one after the other: the same records and height */
        rc = skv_layout_reset(lay, height);  /* a bad layout refused before the trace; height all 1 */
        if (rc != SKV_SURF_OK) return rc;
        rc = trace_run(m, d, seed, p, cancel, NULL, out);
        if (rc != SKV_SURF_OK) return rc;
        skv_surf_records r = {(*out)->n_furrows, (*out)->n_points, (*out)->start, (*out)->face, (*out)->pos,
                              (*out)->width, (*out)->depth};
        rc = skv_surf_rasterize(m, &r, lay, profile, 1, cancel, height);
        if (rc != SKV_SURF_OK) { skv_surf_furrows_free(*out); *out = NULL; }
        return rc;
    }
    skv_drawer *dr = NULL;
    rc = skv_drawer_start(m, lay, profile, cancel, height, &dr);
    if (rc != SKV_SURF_OK) return rc;
    rc = trace_run(m, d, seed, p, cancel, dr, out);
    int rd = skv_drawer_finish(dr, rc != SKV_SURF_OK);
    if (rc == SKV_SURF_OK && rd != SKV_SURF_OK) { skv_surf_furrows_free(*out); *out = NULL; rc = rd; }
    return rc;
}

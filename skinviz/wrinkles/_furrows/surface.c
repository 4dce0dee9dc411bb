/* skinviz surface furrows: the mesh precompute (adjacency, face frames, connected pieces), the face
 * search, large work arrays and the parameter checks (see surface.h). The tracer is in
 * surface_trace.c, the rasteriser in surface_raster.c. */
#if defined(__linux__) && !defined(_DEFAULT_SOURCE)
#define _DEFAULT_SOURCE /* posix_memalign, madvise */
#endif
#include "surface_internal.h"

#include <stdlib.h>
#include <string.h>
#if defined(__linux__)
#include <sys/mman.h>
#endif

/* --------------------------------------------------------------------------- memory ------- */

#define BIG_BYTES ((size_t)4 << 20)  /* from this size on, arrays ask for huge pages */
#define HUGE_BYTES ((size_t)2 << 20)

void *skv_big_alloc(size_t bytes) {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    if (bytes >= BIG_BYTES) {
        void *p = NULL;
        if (posix_memalign(&p, HUGE_BYTES, bytes) != 0) return NULL;
        (void)madvise(p, bytes & ~(HUGE_BYTES - 1), MADV_HUGEPAGE); /* only a hint: ignore a refusal */
        return p;
    }
#endif
    return malloc(bytes ? bytes : 1);
}

void *skv_big_grow(void *p, size_t old_bytes, size_t new_bytes) {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    if (new_bytes >= BIG_BYTES) {
        void *q = skv_big_alloc(new_bytes);
        if (!q) return NULL;
        if (p) memcpy(q, p, old_bytes < new_bytes ? old_bytes : new_bytes);
        free(p);
        return q;
    }
#endif
    (void)old_bytes;
    return realloc(p, new_bytes ? new_bytes : 1);
}

/* ------------------------------------------------------------------------------ mesh ------- */

typedef struct { uint64_t key; int32_t face, edge; } edge_rec;

static int cmp_edge(const void *pa, const void *pb) {
    const edge_rec *a = pa, *b = pb;
    if (a->key != b->key) return a->key < b->key ? -1 : 1;
    if (a->face != b->face) return a->face < b->face ? -1 : 1;
    return a->edge - b->edge;
}

void skv_surf_mesh_free(skv_surf_mesh *m) {
    if (!m) return;
    free(m->V); free(m->F); free(m->ext); free(m->intl); free(m->valid); free(m->nb); free(m->nbe); free(m->fr);
    free(m->comp_start); free(m->comp_faces); free(m->comp_box);
    free(m);
}

static void face_frame(skv_surf_mesh *m, int32_t f) {
    double *fr = m->fr + (size_t)f * FR_SIZE;
    memset(fr, 0, sizeof(double) * FR_SIZE);
    m->valid[f] = 0;
    const int32_t *t = m->F + 3 * (size_t)f;
    for (int k = 0; k < 3; k++)
        if (t[k] < 0 || t[k] >= m->nv) return;
    if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2]) return;
    const double *p[3] = {m->V + 3 * (size_t)t[0], m->V + 3 * (size_t)t[1], m->V + 3 * (size_t)t[2]};
    for (int k = 0; k < 3; k++)
        for (int c = 0; c < 3; c++)
            if (!isfinite(p[k][c]) || fabs(p[k][c]) > 1e150) return;
    double e1[3], e2[3], n[3];
    sub3(e1, p[1], p[0]);
    sub3(e2, p[2], p[0]);
    cross3(n, e1, e2);
    double a2 = sqrt(dot3(n, n)), scale = dot3(e1, e1) + dot3(e2, e2);
    if (!(a2 > 1e-12 * scale) || !(a2 > 1e-280) || !isfinite(a2)) return;
    for (int c = 0; c < 3; c++) {
        fr[FR_N + c] = n[c] / a2;
        fr[FR_C + c] = (p[0][c] + p[1][c] + p[2][c]) / 3.0;
    }
    double r = 0.0;
    for (int k = 0; k < 3; k++) {
        double d[3];
        sub3(d, p[k], fr + FR_C);
        double l = sqrt(dot3(d, d));
        if (l > r) r = l;
        double e[3], g[3];
        sub3(e, p[(k + 2) % 3], p[(k + 1) % 3]);
        cross3(g, fr + FR_N, e);
        for (int c = 0; c < 3; c++) fr[FR_G + 3 * k + c] = g[c] / a2;
        fr[FR_GG + k] = dot3(fr + FR_G + 3 * k, fr + FR_G + 3 * k);
        for (int c = 0; c < 3; c++) fr[FR_P + 3 * k + c] = p[k][c];
        fr[FR_EE + k] = dot3(e, e);
    }
    fr[FR_R] = r * (1.0 + 1e-9);
    fr[FR_A] = 0.5 * a2;
    m->valid[f] = 1;
}

/* x's lowest 21 bits spread to every third bit. */
static uint64_t spread3(uint64_t x) {
    x &= 0x1fffff;
    x = (x | x << 32) & 0x1f00000000ffffull;
    x = (x | x << 16) & 0x1f0000ff0000ffull;
    x = (x | x << 8) & 0x100f00f00f00f00full;
    x = (x | x << 4) & 0x10c30c30c30c30c3ull;
    x = (x | x << 2) & 0x1249249249249249ull;
    return x;
}

typedef struct { uint64_t key; int32_t face; } zkey;
static int cmp_zkey(const void *pa, const void *pb) {
    const zkey *a = pa, *b = pb;
    if (a->key != b->key) return a->key < b->key ? -1 : 1;
    return (a->face > b->face) - (a->face < b->face);
}

/* The mesh's order of the caller's faces (see struct skv_surf_mesh): by the Morton code of their
 * centroids in the centroids' bounding cube (21 bits an axis), the caller's order among equal codes;
 * faces without a finite centroid (an index out of range, a coordinate not finite) last. ext[k]: the
 * caller's number of the k-th. */
static int face_order(int32_t nv, int32_t nf, const double *V, const int32_t *F, int32_t *ext) {
    zkey *z = malloc(sizeof(zkey) * (size_t)(nf > 0 ? nf : 1));
    double *c = malloc(sizeof(double) * 3 * (size_t)(nf > 0 ? nf : 1));
    if (!z || !c) { free(z); free(c); return SKV_SURF_ENOMEM; }
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int32_t f = 0; f < nf; f++) {
        const int32_t *t = F + 3 * (size_t)f;
        double *x = c + 3 * (size_t)f;
        int ok = 1;
        for (int k = 0; k < 3; k++) ok = ok && t[k] >= 0 && t[k] < nv;
        for (int a = 0; a < 3; a++) {
            x[a] = ok ? (V[3 * (size_t)t[0] + a] + V[3 * (size_t)t[1] + a] + V[3 * (size_t)t[2] + a]) / 3.0 : NAN;
            ok = ok && isfinite(x[a]);
        }
        if (!ok) { x[0] = NAN; continue; }
        for (int a = 0; a < 3; a++) { if (x[a] < lo[a]) lo[a] = x[a]; if (x[a] > hi[a]) hi[a] = x[a]; }
    }
    double ext3 = 0.0;
    for (int a = 0; a < 3; a++) if (hi[a] - lo[a] > ext3) ext3 = hi[a] - lo[a];
    double scale = ext3 > 0.0 && isfinite(ext3) ? 2097151.0 / ext3 : 0.0;
    for (int32_t f = 0; f < nf; f++) {
        const double *x = c + 3 * (size_t)f;
        z[f].face = f;
        z[f].key = UINT64_MAX;
        if (!isfinite(x[0])) continue;
        uint64_t key = 0;
        for (int a = 0; a < 3; a++) {
            double q = (x[a] - lo[a]) * scale;
            uint64_t qi = q > 0.0 ? (q < 2097151.0 ? (uint64_t)q : 2097151u) : 0u;
            key |= spread3(qi) << a;
        }
        z[f].key = key;
    }
    free(c);
    qsort(z, (size_t)nf, sizeof *z, cmp_zkey);
    for (int32_t k = 0; k < nf; k++) ext[k] = z[k].face;
    free(z);
    return SKV_SURF_OK;
}

int skv_surf_mesh_new(int32_t nv, int32_t nf, const double *V, const int32_t *F, skv_surf_mesh **out) {
    if (!out) return SKV_SURF_EINVAL;
    *out = NULL;
    if (nv < 0 || nf < 0 || nf > SKV_SURF_MAX_FACES || (nv > 0 && !V) || (nf > 0 && !F)) return SKV_SURF_EINVAL;
    skv_surf_mesh *m = calloc(1, sizeof *m);
    if (!m) return SKV_SURF_ENOMEM;
    m->nv = nv; m->nf = nf;
    size_t snv = (size_t)nv, snf = (size_t)nf;
    m->V = skv_big_alloc(sizeof(double) * 3 * (snv ? snv : 1));
    m->F = skv_big_alloc(sizeof(int32_t) * 3 * (snf ? snf : 1));
    m->ext = malloc(sizeof(int32_t) * (snf ? snf : 1));
    m->intl = malloc(sizeof(int32_t) * (snf ? snf : 1));
    m->valid = malloc(snf ? snf : 1);
    m->nb = skv_big_alloc(sizeof(int32_t) * 3 * (snf ? snf : 1));
    m->nbe = malloc(3 * (snf ? snf : 1));
    m->fr = skv_big_alloc(sizeof(double) * FR_SIZE * (snf ? snf : 1));
    m->comp_faces = malloc(sizeof(int32_t) * (snf ? snf : 1));
    edge_rec *er = malloc(sizeof(edge_rec) * 3 * (snf ? snf : 1));
    if (!m->V || !m->F || !m->ext || !m->intl || !m->valid || !m->nb || !m->nbe || !m->fr || !m->comp_faces || !er ||
        face_order(nv, nf, V, F, m->ext) != SKV_SURF_OK) {
        free(er);
        skv_surf_mesh_free(m);
        return SKV_SURF_ENOMEM;
    }
    if (nv) memcpy(m->V, V, sizeof(double) * 3 * snv);
    for (int32_t f = 0; f < nf; f++) {
        m->intl[m->ext[f]] = f;
        memcpy(m->F + 3 * (size_t)f, F + 3 * (size_t)m->ext[f], sizeof(int32_t) * 3);
    }
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    size_t ne = 0;
    for (int32_t f = 0; f < nf; f++) {
        face_frame(m, f);
        for (int k = 0; k < 3; k++) { m->nb[3 * (size_t)f + k] = -1; m->nbe[3 * (size_t)f + k] = 0; }
        if (!m->valid[f]) continue;
        const int32_t *t = m->F + 3 * (size_t)f;
        for (int k = 0; k < 3; k++) {
            const double *p = m->V + 3 * (size_t)t[k];
            for (int c = 0; c < 3; c++) { if (p[c] < lo[c]) lo[c] = p[c]; if (p[c] > hi[c]) hi[c] = p[c]; }
            uint32_t a = (uint32_t)t[(k + 1) % 3], b = (uint32_t)t[(k + 2) % 3];
            if (a > b) { uint32_t s = a; a = b; b = s; }
            er[ne].key = ((uint64_t)a << 32) | b;
            er[ne].face = f;
            er[ne].edge = k;
            ne++;
        }
    }
    qsort(er, ne, sizeof *er, cmp_edge);
    for (size_t i = 0; i < ne;) {
        size_t j = i + 1;
        while (j < ne && er[j].key == er[i].key) j++;
        if (j - i == 2 && er[i].face != er[i + 1].face) { /* manifold edge: exactly two faces */
            m->nb[3 * (size_t)er[i].face + er[i].edge] = er[i + 1].face;
            m->nbe[3 * (size_t)er[i].face + er[i].edge] = (int8_t)er[i + 1].edge;
            m->nb[3 * (size_t)er[i + 1].face + er[i + 1].edge] = er[i].face;
            m->nbe[3 * (size_t)er[i + 1].face + er[i + 1].edge] = (int8_t)er[i].edge;
        }
        i = j;
    }
    free(er);
    m->diag = 0.0;
    if (lo[0] <= hi[0]) {
        double d[3] = {hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]};
        m->diag = sqrt(dot3(d, d));
    }
    /* connected pieces, numbered by their lowest face; faces ascending within each piece (in the
     * mesh's order: the seeds' order) */
    int32_t *label = malloc(sizeof(int32_t) * (snf ? snf : 1));
    int32_t *queue = malloc(sizeof(int32_t) * (snf ? snf : 1));
    int32_t *count = NULL;
    if (!label || !queue) { free(label); free(queue); skv_surf_mesh_free(m); return SKV_SURF_ENOMEM; }
    for (int32_t f = 0; f < nf; f++) label[f] = -1;
    int32_t nc = 0;
    for (int32_t f = 0; f < nf; f++) {
        if (!m->valid[f] || label[f] >= 0) continue;
        int32_t qh = 0, qt = 0;
        queue[qt++] = f;
        label[f] = nc;
        while (qh < qt) {
            int32_t g = queue[qh++];
            for (int k = 0; k < 3; k++) {
                int32_t h = m->nb[3 * (size_t)g + k];
                if (h >= 0 && label[h] < 0) { label[h] = nc; queue[qt++] = h; }
            }
        }
        nc++;
    }
    m->ncomp = nc;
    m->comp_start = calloc((size_t)nc + 1, sizeof(int32_t));
    count = calloc((size_t)nc + 1, sizeof(int32_t));
    if (!m->comp_start || !count) { free(label); free(queue); free(count); skv_surf_mesh_free(m); return SKV_SURF_ENOMEM; }
    for (int32_t f = 0; f < nf; f++) if (label[f] >= 0) m->comp_start[label[f] + 1]++;
    for (int32_t c = 0; c < nc; c++) m->comp_start[c + 1] += m->comp_start[c];
    for (int32_t f = 0; f < nf; f++)
        if (label[f] >= 0) m->comp_faces[m->comp_start[label[f]] + count[label[f]]++] = f;
    free(label); free(queue); free(count);
    m->comp_box = malloc(sizeof(double) * 4 * ((size_t)nc ? (size_t)nc : 1));
    if (!m->comp_box) { skv_surf_mesh_free(m); return SKV_SURF_ENOMEM; }
    for (int32_t c = 0; c < nc; c++) { /* (the tracer's searches over a whole piece) */
        double blo[3] = {INFINITY, INFINITY, INFINITY}, bhi[3] = {-INFINITY, -INFINITY, -INFINITY}, d2 = 0.0;
        for (int32_t i = m->comp_start[c]; i < m->comp_start[c + 1]; i++) {
            const double *P = m->fr + (size_t)m->comp_faces[i] * FR_SIZE + FR_P;
            for (int k = 0; k < 9; k++) {
                if (P[k] < blo[k % 3]) blo[k % 3] = P[k];
                if (P[k] > bhi[k % 3]) bhi[k % 3] = P[k];
            }
        }
        double *b = m->comp_box + 4 * (size_t)c;
        for (int k = 0; k < 3; k++) { b[k] = 0.5 * (blo[k] + bhi[k]); d2 += (bhi[k] - blo[k]) * (bhi[k] - blo[k]); }
        b[3] = isfinite(d2) ? 0.5 * sqrt(d2) : INFINITY;
    }
    *out = m;
    return SKV_SURF_OK;
}

int32_t skv_surf_mesh_faces(const skv_surf_mesh *m) { return m ? m->nf : 0; }
int32_t skv_surf_mesh_vertices(const skv_surf_mesh *m) { return m ? m->nv : 0; }

int skv_surf_mesh_adjacency(const skv_surf_mesh *m, int32_t *out) {
    if (!m || (!out && m->nf)) return SKV_SURF_EINVAL;
    for (int32_t fe = 0; fe < m->nf; fe++)
        for (int k = 0; k < 3; k++) {
            int32_t h = m->nb[3 * (size_t)m->intl[fe] + k];
            out[3 * (size_t)fe + k] = h >= 0 ? m->ext[h] : -1;
        }
    return SKV_SURF_OK;
}

int face_search_init(face_search *s, int32_t nf) {
    size_t n = nf > 0 ? (size_t)nf : 1;
    s->stamp = calloc(n, sizeof(uint32_t));
    s->queue = malloc(sizeof(int32_t) * n);
    s->cur = 0;
    if (!s->stamp || !s->queue) { face_search_free(s); return SKV_SURF_ENOMEM; }
    return SKV_SURF_OK;
}

void face_search_free(face_search *s) {
    free(s->stamp); free(s->queue);
    s->stamp = NULL; s->queue = NULL;
}

int32_t gather_begin(const skv_surf_mesh *m, face_search *s, int32_t f0) {
    if (f0 < 0 || f0 >= m->nf) return 0;
    if (++s->cur == 0) { /* stamp wrapped: clear */
        memset(s->stamp, 0, sizeof(uint32_t) * (size_t)m->nf);
        s->cur = 1;
    }
    s->queue[0] = f0;
    s->stamp[f0] = s->cur;
    return 1;
}

int32_t gather_expand(const skv_surf_mesh *m, face_search *s, int32_t g, const double c[3], double r, int32_t qt) {
    const int32_t *nb = m->nb + 3 * (size_t)g;
    /* a bound from below first: the distance to the edge's line in g's plane is the barycentric
     * coordinate over its gradient's length (the exact test only where the ball may reach) */
    const double *fr = m->fr + (size_t)g * FR_SIZE;
    double dc[3];
    sub3(dc, c, fr + FR_C);
    double rr = r * (1.0 + 1e-9) + 1e-12 * (fabs(dc[0]) + fabs(dc[1]) + fabs(dc[2]));
    for (int k = 0; k < 3; k++) {
        int32_t h = nb[k];
        if (h < 0 || s->stamp[h] == s->cur) continue;
        const double *gk = fr + FR_G + 3 * k;
        double bk = 1.0 / 3.0 + dot3(gk, dc);
        if (bk > 0.0 && bk * bk > rr * rr * fr[FR_GG + k]) continue;
        /* enter h only where the ball around c reaches the shared edge: along the surface */
        const double *e0;
        double ev[3];
        face_edge(m, g, k, &e0, ev);
        if (dist2_point_seg(c, e0, ev, fr[FR_EE + k]) > r * r) continue;
        s->stamp[h] = s->cur;
        s->queue[qt++] = h;
    }
    return qt;
}

int32_t gather_faces(const skv_surf_mesh *m, face_search *s, int32_t f0, const double c[3], double r) {
    int32_t qt = gather_begin(m, s, f0);
    for (int32_t qh = 0; qh < qt; qh++) qt = gather_expand(m, s, s->queue[qh], c, r, qt);
    return qt;
}

/* ------------------------------------------------------------------------- parameters ------ */

double skv_surf_search_work(const skv_surf_mesh *m, const skv_surf_params *p) {
    if (!m || !p) return 0.0;
    double seeds = 0.0, area = 0.0, nf = (double)m->comp_start[m->ncomp];
    for (int32_t c = 0; c < m->ncomp; c++) {
        double a = 0.0;
        for (int32_t i = m->comp_start[c]; i < m->comp_start[c + 1]; i++) a += m->fr[(size_t)m->comp_faces[i] * FR_SIZE + FR_A];
        double k = ceil(p->seed_density * a);
        seeds += k > 0.0 ? k : 0.0;
        area += a;
    }
    if (!(nf > 0.0)) return 0.0;
    if (!(area > 0.0) || !isfinite(area) || !isfinite(seeds)) return INFINITY;
    double d0 = p->density0, d2 = p->density0 + 2.0 * p->density1, dmax = d0 > d2 ? d0 : d2;
    double rbar = sqrt(area / nf), r = 0.5 * (dmax > 0.0 ? dmax : 0.0) + rbar;
    double per = 1.0 + 3.141592653589793 * r * r * (nf / area);
    if (!(per <= nf)) per = nf;
    return 2.0 * ((p->centroids ? nf : 0.0) + seeds) * per;
}

static int all_finite(const skv_surf_params *p) {
    const double v[] = {p->angle0, p->angle1, p->length0, p->length1, p->density0, p->density1, p->width0,
                        p->width1, p->depth0, p->depth1, p->depth2, p->limit0, p->limit1, p->seed_density, p->max_turn};
    for (size_t i = 0; i < sizeof v / sizeof v[0]; i++)
        if (!isfinite(v[i]) || fabs(v[i]) > 1e100) return 0;
    return 1;
}

int skv_surf_check_params(const skv_surf_mesh *m, const skv_surf_params *p) {
    if (!p || !all_finite(p)) return SKV_SURF_EINVAL;
    if (p->substeps < 1 || p->substeps > 64 || p->max_steps < 1 || p->max_steps > 1000000 || p->seed_density < 0 ||
        !(p->max_turn >= 0.0 && p->max_turn <= 3.141592653589793))
        return SKV_SURF_EINVAL;
    for (int e = 0; e <= 2; e += 2) { /* linear functions: their extremes on [0, 2] are at the ends */
        double x = e, len = p->length0 + p->length1 * x, den = p->density0 + p->density1 * x;
        double wid = p->width0 + p->width1 * x;
        if (!(len > 0.0) || !(den > 0.0)) return SKV_SURF_ELIMIT;
        if (wid > SKV_SURF_MAX_WIDTH_RATIO * den) return SKV_SURF_ELIMIT;
        if (m && len < SKV_SURF_MIN_LENGTH_RATIO * m->diag) return SKV_SURF_ELIMIT;
        if (m && den < SKV_SURF_MIN_LENGTH_RATIO * m->diag) return SKV_SURF_ELIMIT; /* a band of ~0 blocks no seed */
    }
    if (m) {
        double seeds = 0.0;
        for (int32_t c = 0; c < m->ncomp; c++) {
            double a = 0.0;
            for (int32_t i = m->comp_start[c]; i < m->comp_start[c + 1]; i++) a += m->fr[(size_t)m->comp_faces[i] * FR_SIZE + FR_A];
            seeds += ceil(p->seed_density * a);
        }
        if (!(seeds <= SKV_SURF_MAX_SEEDS)) return SKV_SURF_ELIMIT;
        if (!(skv_surf_search_work(m, p) <= SKV_SURF_MAX_SEARCH_WORK)) return SKV_SURF_ELIMIT;
        /* at |d| = 1: f_density(1) apart, the shortest sub-steps (f_length(1) / substeps) */
        double cell = (p->density0 + p->density1) * ((p->length0 + p->length1) / p->substeps), work = 0.0;
        for (int32_t f = 0; f < m->nf; f++) {
            double e = m->valid[f] ? m->fr[(size_t)f * FR_SIZE + FR_A] / cell : 0.0;
            if (isfinite(e)) work += e * e;
        }
        if (!(cell > 0.0) || !(work <= SKV_SURF_MAX_FACE_WORK)) return SKV_SURF_ELIMIT;
    }
    return SKV_SURF_OK;
}

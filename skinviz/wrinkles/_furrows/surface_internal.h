/* Internals shared by surface.c (mesh precompute, tracer) and surface_raster.c (rasteriser). */
#ifndef SKINVIZ_SURFACE_INTERNAL_H
#define SKINVIZ_SURFACE_INTERNAL_H

#include "surface.h"

#include <math.h>

/* Per-face frame: normal (unit), centroid, bounding radius about the centroid, area, the gradients
 * of the three barycentric coordinates (g_k = n x (p_{k+2} - p_{k+1}) / 2A) and their squared
 * lengths, the corners p_k, and the squared lengths of the edges (edge k: p_{k+1} to p_{k+2}). The
 * searches over faces read one face's four cache lines, not the vertex array as well. */
enum { FR_N = 0, FR_C = 3, FR_R = 6, FR_A = 7, FR_G = 8, FR_GG = 17, FR_P = 20, FR_EE = 29, FR_SIZE = 32 };

/* The mesh keeps its faces in an order of its own, along a space-filling curve through their
 * centroids (a Morton order), so that faces near each other on the surface lie near each other in
 * memory: the caller's order is often arbitrary (a scan's, a decimation's: neighbours thousands of
 * faces apart). Everything inside numbers faces so, and the seeds are tried in this order (each
 * furrow then starts near the last, its faces and buckets in the cache), so the records do not depend
 * on the caller's order of the faces; the functions of surface.h take and give the caller's numbers
 * (ext, intl). */
struct skv_surf_mesh {
    int32_t nv, nf;
    double *V;        /* nv x 3 */
    int32_t *F;       /* nf x 3: the caller's triangles, in the mesh's order */
    int32_t *ext;     /* nf: the caller's number of each face */
    int32_t *intl;    /* nf: the mesh's number of the caller's face k */
    uint8_t *valid;   /* nf: indices in range, finite, non-degenerate */
    int32_t *nb;      /* nf x 3: face across edge k (opposite corner k), -1 border */
    int8_t *nbe;      /* nf x 3: that edge's index in the neighbour */
    double *fr;       /* nf x FR_SIZE */
    int32_t ncomp;    /* connected pieces (through nb) of valid faces */
    int32_t *comp_start; /* ncomp + 1 offsets into comp_faces */
    int32_t *comp_faces; /* valid faces, grouped by piece (numbered by their lowest face), ascending
                          * within a piece (both in the mesh's order) */
    double *comp_box;    /* ncomp x 4: the centre and half diagonal of each piece's corners' bounding box */
    double diag;      /* bounding-box diagonal of the valid faces' vertices */
};

/* The mesh's number of the caller's face fe, -1 when fe is out of range. */
static inline int32_t mesh_face(const skv_surf_mesh *m, int32_t fe) { return fe >= 0 && fe < m->nf ? m->intl[fe] : -1; }

/* Large work arrays (free with free()): from a few MB on, in huge pages where the system has them
 * (fewer page faults and TLB misses on the tracer's and rasteriser's arrays); skv_big_grow keeps the
 * first old_bytes, as realloc does. NULL when out of memory. */
void *skv_big_alloc(size_t bytes);
void *skv_big_grow(void *p, size_t old_bytes, size_t new_bytes);

/* The rasteriser as a consumer of furrows while they are traced (surface_raster.c): start it (it
 * draws on a thread of its own), push each finished furrow's points (copied: the caller may move
 * them), finish (waits for the drawing; abort: stop it, height all 1). The height is
 * skv_surf_rasterize's of all pushed furrows, bit for bit. */
typedef struct skv_drawer skv_drawer;
int skv_drawer_start(const skv_surf_mesh *m, const skv_surf_layout *lay, int32_t profile, volatile int *cancel,
                     float *height, skv_drawer **out);
int skv_drawer_push(skv_drawer *d, int64_t npts, const double *pos, const double *width, const double *depth,
                    const int32_t *face);
int skv_drawer_finish(skv_drawer *d, int abort);
/* SKV_SURF_EINVAL when lay is not a valid layout (or height is NULL with texels), else height all 1. */
int skv_layout_reset(const skv_surf_layout *lay, float *height);

/* A breadth-first search over faces within a radius (see gather_faces). */
typedef struct face_search {
    uint32_t *stamp; /* nf */
    uint32_t cur;
    int32_t *queue;  /* nf */
} face_search;

int face_search_init(face_search *s, int32_t nf);
void face_search_free(face_search *s);
/* The faces reachable from f0 through neighbours whose shared edge comes within r of c (f0 always
 * first); returns their count, listed in s->queue. */
int32_t gather_faces(const skv_surf_mesh *m, face_search *s, int32_t f0, const double c[3], double r);
/* The same search a face at a time: gather_begin lists f0 (returns 1; 0 when f0 is out of range),
 * gather_expand appends the unlisted neighbours of listed face g that the search enters after the
 * qt listed so far and returns the new count. Expanding s->queue[0], [1], ... in turn until none is
 * left lists what gather_faces does, in the same order. */
int32_t gather_begin(const skv_surf_mesh *m, face_search *s, int32_t f0);
int32_t gather_expand(const skv_surf_mesh *m, face_search *s, int32_t g, const double c[3], double r, int32_t qt);

/* 0: the tracer always walks the faces in its searches, never the piece's segments (the same records;
 * for the fuzz driver's comparison). */
extern int skv_surf_whole_search;

/* A function inlined where it is called (a per-candidate test in a hot loop; the call would cost more
 * than its common early return). */
#if defined(__GNUC__) || defined(__clang__)
#define SKV_HOT_INLINE inline __attribute__((always_inline))
#else
#define SKV_HOT_INLINE inline
#endif

/* A hint to fetch the cache line at p (no effect on results; nothing where the compiler has no such
 * builtin). */
#if defined(__GNUC__) || defined(__clang__)
#define SKV_PREFETCH(p) __builtin_prefetch(p)
#else
#define SKV_PREFETCH(p) ((void)(p))
#endif

static inline double dot3(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
static inline void sub3(double o[3], const double a[3], const double b[3]) {
    o[0] = a[0] - b[0]; o[1] = a[1] - b[1]; o[2] = a[2] - b[2];
}
static inline void cross3(double o[3], const double a[3], const double b[3]) {
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}

/* Squared distance from p to segment [a, a + ab] (abl2 = |ab|^2, may be 0). */
static inline double dist2_point_seg(const double p[3], const double a[3], const double ab[3], double abl2) {
    double ap[3];
    sub3(ap, p, a);
    double t = abl2 > 0.0 ? dot3(ap, ab) / abl2 : 0.0;
    t = t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
    double d[3] = {ap[0] - t * ab[0], ap[1] - t * ab[1], ap[2] - t * ab[2]};
    return dot3(d, d);
}

/* Squared distance between segments [p, p + u] and [q, q + v] (closest points, clamped). */
static inline double dist2_seg_seg(const double p[3], const double u[3], double uu, const double q[3], const double v[3],
                                   double vv) {
    double r[3];
    sub3(r, p, q);
    double f = dot3(v, r), sc, tc;
    if (uu <= 1e-300) {
        sc = 0.0;
        tc = vv > 1e-300 ? f / vv : 0.0;
    } else {
        double c = dot3(u, r);
        if (vv <= 1e-300) {
            tc = 0.0;
            sc = -c / uu;
        } else {
            double b = dot3(u, v), den = uu * vv - b * b;
            sc = den > 1e-14 * uu * vv ? (b * f - c * vv) / den : 0.0;
            sc = sc < 0 ? 0 : (sc > 1 ? 1 : sc);
            tc = (b * sc + f) / vv;
            if (tc < 0) { tc = 0; sc = -c / uu; }
            else if (tc > 1) { tc = 1; sc = (b - c) / uu; }
        }
        sc = sc < 0 ? 0 : (sc > 1 ? 1 : sc);
    }
    tc = tc < 0 ? 0 : (tc > 1 ? 1 : tc);
    double d[3];
    for (int k = 0; k < 3; k++) d[k] = p[k] + sc * u[k] - q[k] - tc * v[k];
    return dot3(d, d);
}

/* Edge k of face f (opposite corner k) as a start point and a vector (its squared length is
 * fr[FR_EE + k]). */
static inline void face_edge(const skv_surf_mesh *m, int32_t f, int k, const double **e0, double ev[3]) {
    const double *P = m->fr + (size_t)f * FR_SIZE + FR_P;
    *e0 = P + 3 * (k == 2 ? 0 : k + 1);
    sub3(ev, P + 3 * (k == 0 ? 2 : k - 1), *e0);
}

#endif

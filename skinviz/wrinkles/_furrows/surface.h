/* skinviz surface furrows: thesis sec. 3.3 traced on the triangle mesh itself, in millimetres.
 *
 * Plain C99, no Python. Independent of any texture layout: furrows are polylines of points on the
 * surface (face + barycentric coordinates + 3D position), traced once per field edit and then
 * rasterised into any layout at any resolution (skv_surf_rasterize).
 *
 * Safety: every function validates its sizes and never reads or writes outside the buffers it is
 * given; non-finite coordinates or vectors, out-of-range indices, zero-area faces are "no surface /
 * no direction there". Determinism: every random choice comes from splitmix64 streams seeded from
 * the caller's seed; equal inputs give bit-identical outputs. Cancel: the long-running functions
 * poll a caller-owned flag (*cancel != 0) at least every few thousand elementary steps and then
 * return SKV_SURF_ECANCEL, freeing what they allocated.
 *
 * Topology: two faces are neighbours across an edge used by exactly those two valid faces
 * (manifold edge); any other edge (border, non-manifold, next to a degenerate face) is a border.
 * Proximity (the occupancy buffer B, the meeting test, the rasteriser's reach) is searched over the
 * faces reachable from the query's face through neighbours that come within the search radius, so
 * it is along the surface: parts that touch through the air (two fingers, two sides of a thin
 * plate) never see each other.
 */
#ifndef SKINVIZ_SURFACE_H
#define SKINVIZ_SURFACE_H

#include <stddef.h>
#include <stdint.h>

#include "furrows.h" /* SKV_ANGLE_* */

#define SKV_SURF_OK 0
#define SKV_SURF_ENOMEM (-1)
#define SKV_SURF_EINVAL (-2)   /* bad sizes, NULL buffers, non-finite parameters */
#define SKV_SURF_ECANCEL (-3)  /* *cancel was set: stopped early, nothing returned */
#define SKV_SURF_ELIMIT (-4)   /* parameters that would run for minutes (see skv_surf_check_params) */

/* Largest counts the core accepts. */
#define SKV_SURF_MAX_FACES 50000000
#define SKV_SURF_MAX_SEEDS 20000000   /* random seeds per field */
#define SKV_SURF_MAX_WIDTH_RATIO 1.0  /* f_width(x) <= ratio * f_density(x) for x in [0, 2] */
#define SKV_SURF_MIN_LENGTH_RATIO 1e-4 /* f_length(x), f_density(x) >= ratio * (bounding-box diagonal) */
/* The contact search scans the segments bucketed in each face near a step, so a face that holds n
 * segments costs about n^2 tests: the sum over faces of (area / (f_density(1) * f_length(1) /
 * substeps))^2, the expected segments of a field per face squared, is at most this. Measured on a
 * square of two triangles at the default spacing (about 20 ns per unit): 100 mm 3e7, 0.6 s; 200 mm
 * 5e8, 10 s; 400 mm 8e9, 174 s. The bundled parts and presets need 9e4 (hand) to 3e7 (forearm-child). */
#define SKV_SURF_MAX_FACE_WORK 2e8
/* The other end: a band f_density as wide as the mesh (its lengths in other units, say a hand in
 * metres read as millimetres) makes every seed's band test, and every step's contact search, read
 * nearly every face: skv_surf_search_work is at most this (about 15 to 30 s). Measured, 2 furrows
 * each: a 0.19 mm hand of 13k faces 3.4e8, traced in 2.4 s; a 0.23 mm head of 33k faces 2.2e9,
 * 7.5 s. The bundled parts and presets in mm need 7e5 to 4e6. */
#define SKV_SURF_MAX_SEARCH_WORK 4e9

/* Drawing (the rasteriser and the streaming drawer alike) merges a run of consecutive segments of a
 * furrow into one segment from the run's first point to its last where the points between lie
 * within SKV_SURF_MERGE_FRAC of the first segment's width of that chord, and the widths and depths
 * within SKV_SURF_MERGE_WTOL of the first's (which the merged segment takes); at most
 * SKV_SURF_MERGE_RUN segments, each drawing (finite, with a width and a depth). Runs are taken
 * greedily from each furrow's first point. The furrow drawn moves by at most 1 % of its width, the
 * same at every resolution; the records are never changed. On the hand a third fewer segments are
 * searched and drawn. */
#define SKV_SURF_MERGE_FRAC 0.01
#define SKV_SURF_MERGE_WTOL 0.02
#define SKV_SURF_MERGE_RUN 4

/* Furrow profiles: SKV_PROFILE_* of furrows.h (the same cross-sections as the thesis method). */
/* The random rotation's distributions are the thesis method's: SKV_ANGLE_* of furrows.h. */
/* Why a furrow end ended. */
enum { SKV_SURF_END_LIMIT = 0, SKV_SURF_END_FURROW = 1, SKV_SURF_END_BORDER = 2, SKV_SURF_END_NODIR = 3 };

/* Parameters of one field, lengths in mesh units (mm for the bundled parts). With x = |d| clamped
 * to [0, 2]:
 *   f_angle(x)   = angle0 + angle1 x          radians, size of the random turn per step
 *   f_length(x)  = length0 + length1 x        step length
 *   f_density(x) = density0 + density1 x      width of the band marked in B
 *   f_width(x)   = width0 + width1 x          furrow width (also the meeting distance)
 *   f_depth(x)   = depth0 + depth1 x + depth2 x^2   (height units: drawn at 1 - f_depth)
 *   f_limit(x)   = floor(limit0 + limit1 x)   N_limit (ALGORITHM-NOTES reading)
 * seed_density: random seeds per unit area after the centroids (per connected piece: ceil(seed_density
 * * piece area)). substeps: the most sub-steps per step (>= 1): the heading turns by an equal part of
 * the step's turn before each, so a furrow is a curve of bounded curvature, not a polyline kinking
 * per step. max_turn (radians, 0 .. pi): a step takes the fewest sub-steps, at most substeps, that
 * turn by at most max_turn each (a nearly straight step is one piece); 0: always substeps. */
typedef struct skv_surf_params {
    double angle0, angle1;
    double length0, length1;
    double density0, density1;
    double width0, width1;
    double depth0, depth1, depth2;
    double limit0, limit1;
    double seed_density;
    double max_turn;      /* 0 .. pi */
    int32_t angle_dist;   /* SKV_ANGLE_* (furrows.h) */
    int32_t substeps;     /* 1 .. 64 */
    int32_t centroids;    /* 1: seed at face centroids first (steps 2/6) */
    int32_t max_steps;    /* hard cap on the steps of one furrow half (>= 1) */
} skv_surf_params;

/* The mesh with its precompute (adjacency, face frames, components); copies V and F. Faces are
 * numbered as in F in everything these functions take and give; the seeds are tried in an order of
 * the surface's own (a space-filling curve through the face centroids), so the furrows do not depend
 * on the order of F. */
typedef struct skv_surf_mesh skv_surf_mesh;

/* V: nv x 3 float64; F: nf x 3 int32. */
int skv_surf_mesh_new(int32_t nv, int32_t nf, const double *V, const int32_t *F, skv_surf_mesh **out);
void skv_surf_mesh_free(skv_surf_mesh *m);
int32_t skv_surf_mesh_faces(const skv_surf_mesh *m);
int32_t skv_surf_mesh_vertices(const skv_surf_mesh *m);
/* out: nf x 3 int32, the face across edge k (opposite vertex k), -1 for a border. */
int skv_surf_mesh_adjacency(const skv_surf_mesh *m, int32_t *out);

/* SKV_SURF_OK, or why p is refused: SKV_SURF_EINVAL (non-finite, substeps/max_steps out of range,
 * negative seed density), SKV_SURF_ELIMIT (f_length <= 0 or below SKV_SURF_MIN_LENGTH_RATIO of the
 * mesh's diagonal, f_density <= 0 or below that ratio of the diagonal (a band that blocks no seed:
 * every seed becomes a furrow), f_width > SKV_SURF_MAX_WIDTH_RATIO f_density somewhere on
 * [0, 2], more than SKV_SURF_MAX_SEEDS random seeds, faces so large for the spacing that the
 * search would exceed SKV_SURF_MAX_FACE_WORK, or a band so wide for the mesh that its searches would
 * exceed SKV_SURF_MAX_SEARCH_WORK). m may be NULL (then no size checks). */
int skv_surf_check_params(const skv_surf_mesh *m, const skv_surf_params *p);
/* The trace's face reads, estimated: 2 x (its seeds, centroids included) x (the faces within half the
 * widest band of a point: 1 + pi (dmax / 2 + rbar)^2 nf / area, at most nf, with nf the valid faces
 * and rbar = sqrt(area / nf) a typical face's size). 0 for a NULL mesh or params. */
double skv_surf_search_work(const skv_surf_mesh *m, const skv_surf_params *p);

typedef struct skv_surf_stats {
    int64_t furrows, points, steps;
    int64_t end_limit, end_furrow, end_border, end_nodir; /* per half */
    int64_t seeds_tested, seeds_blocked; /* blocked: inside B (tested first; then a seed without a field is dropped) */
} skv_surf_stats;

/* Furrow records, core-allocated (skv_surf_furrows_free). Furrow k has points start[k] ..
 * start[k+1]-1, ordered from its end along -F through the seed to its end along +F; seg j (point
 * j to j+1 of one furrow) lies in face face[j] or face[j+1] and has width[j], depth[j] (the last
 * point repeats its segment's values). ends: n_furrows x 2 (SKV_SURF_END_* of the -F end, +F end).
 * seed_point: index of the seed among the furrow's points (from start[k]). */
typedef struct skv_surf_furrows {
    int64_t n_furrows, n_points;
    int64_t *start;      /* n_furrows + 1 */
    int32_t *ends;       /* n_furrows x 2 */
    int64_t *seed_point; /* n_furrows */
    int32_t *face;       /* n_points */
    double *bary;        /* n_points x 3 */
    double *pos;         /* n_points x 3 */
    double *width;       /* n_points */
    double *depth;       /* n_points */
    skv_surf_stats stats;
} skv_surf_furrows;

/* Trace one field (sec. 3.3 steps 2-3, or 6-7, on the surface). d: nv x 3 float64 per-vertex
 * tangent vectors (magnitude 0..2). cancel may be NULL. On success *out is a new record set. */
int skv_surf_trace(const skv_surf_mesh *m, const double *d, uint64_t seed, const skv_surf_params *p,
                   volatile int *cancel, skv_surf_furrows **out);
void skv_surf_furrows_free(skv_surf_furrows *f);

/* Furrows to rasterise (both fields together: the height is the minimum over all, step 8).
 * Arrays as in skv_surf_furrows; start has n_furrows + 1 entries, nondecreasing, <= n_points. */
typedef struct skv_surf_records {
    int64_t n_furrows, n_points;
    const int64_t *start;
    const int32_t *face;
    const double *pos;
    const double *width;
    const double *depth;
} skv_surf_records;

/* Where a layout's texels lie on the surface, per mesh face (skv_surf_layout_index_new): the texels
 * of the face, the map from the surface to texel coordinates fitted to them, its largest stretch
 * and how far the texels stray from it. Built once per layout and mesh; the rasteriser then draws
 * each furrow segment into the texels its footprint covers. */
typedef struct skv_surf_layout_index skv_surf_layout_index;

/* A layout's raster: per texel the mesh face (-1 outside), the barycentric coordinates of the texel
 * centre in it, and the side of the texel's footprint on the surface (mesh units); footprint NULL:
 * footprint_scalar for every texel. width: texels per row (rows of width texels, row 0 at the top;
 * 0: one row of n); n must be a multiple of it. index: NULL, or one built for this layout and mesh
 * (skv_surf_layout_index_new; else the rasteriser builds a temporary one). */
typedef struct skv_surf_layout {
    int64_t n;
    const int32_t *face;     /* n */
    const float *bary;       /* n x 3 */
    const float *footprint;  /* n, or NULL */
    double footprint_scalar;
    int64_t width;
    const skv_surf_layout_index *index;
} skv_surf_layout;

/* The index of lay (its index field is ignored) on mesh m; it stays valid while lay's arrays and m
 * are unchanged. cancel may be NULL (polled once per row of texels: SKV_SURF_ECANCEL). store: the
 * index also keeps the barycentrics and footprint of each texel of its fitted faces (16 bytes each;
 * the drawing then reads them in one block per face and row) when they are at most this many; 0:
 * never. The height drawn is the same either way, bit for bit. */
#define SKV_SURF_POINT_STORE ((int64_t)1 << 22) /* 64 MB: a 2048 x 2048 layout at most */
int skv_surf_layout_index_new(const skv_surf_mesh *m, const skv_surf_layout *lay, int64_t store,
                              volatile int *cancel, skv_surf_layout_index **out);
void skv_surf_layout_index_free(skv_surf_layout_index *ix);

/* height[i] = 1 - (max over furrows of the profile's depth averaged over texel i's footprint, across
 * the furrow), clamped to [0, 1]; 1 outside the mesh. height: n float32, caller-owned. threads: 1 or 2
 * (bands of rows; same result). SKV_SURF_EINVAL also when lay->index was built for another layout
 * size or mesh. */
int skv_surf_rasterize(const skv_surf_mesh *m, const skv_surf_records *r, const skv_surf_layout *lay,
                       int32_t profile, int threads, volatile int *cancel, float *height);

/* skv_surf_trace and skv_surf_rasterize of its records in one call (a field edit): with threads >= 2
 * the trace runs on the calling thread and a second thread draws each furrow into height as soon as
 * it is finished, so the drawing takes no time of its own where the trace is the longer; threads 1:
 * one after the other. *out and height are those of the two calls, bit for bit; on an error or a
 * cancel *out is NULL and height all 1. */
int skv_surf_trace_draw(const skv_surf_mesh *m, const double *d, uint64_t seed, const skv_surf_params *p,
                        const skv_surf_layout *lay, int32_t profile, int threads, volatile int *cancel,
                        skv_surf_furrows **out, float *height);

/* Barycentric coordinates of texel centres in a 2D layout (texel conventions of furrows.h: row 0
 * at the top, centre (j + 0.5, H - i - 0.5), s periodic with period W when periodic). uv: nuv x 2
 * float64, faces: nf x 3 int32 (indexing uv), faceid: W*H int32 (face of faces, or -1), out:
 * W*H x 3 float32 (0 where faceid is -1 or invalid). cancel (may be NULL): polled every 64 rows
 * (SKV_SURF_ECANCEL, out incomplete). */
int skv_surf_layout_bary(int32_t nuv, const double *uv, int32_t nf, const int32_t *faces, int32_t width,
                         int32_t height, int32_t periodic, const int32_t *faceid, float *out, volatile int *cancel);

#endif

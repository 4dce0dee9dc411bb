/* skinviz furrow rasterizer: the C core (thesis sec. 3.3, 4.1, functions 5.1-5.6).
 *
 * It knows nothing of Python: plain C99 on caller-owned buffers. Every function validates its
 * sizes, never writes outside the buffers it is given, and treats non-finite or degenerate input
 * (NaN/Inf coordinates or vectors, zero-area triangles, out-of-range indices) as "no mesh / no
 * furrow there" rather than undefined behaviour.
 *
 * Conventions (the same as skinviz/texture.py):
 *   - texel coordinates (s, t): s right, t up, origin bottom-left, in texel units;
 *   - images are row-major H x W with row 0 at the TOP: texel (row i, col j) has its centre at
 *     (j + 0.5, H - i - 0.5);
 *   - periodic grids wrap s with period W (seam vertices may carry s + W);
 *   - painter's order: where triangles overlap, the highest face index containing a point wins.
 */
#ifndef SKINVIZ_FURROWS_H
#define SKINVIZ_FURROWS_H

#include <stddef.h>
#include <stdint.h>

#define SKV_ABI_VERSION 3

/* Error codes (negative). */
#define SKV_OK 0
#define SKV_ENOMEM (-1)
#define SKV_EINVAL (-2)
#define SKV_ECANCELED (-3) /* the caller's cancel flag was set: the outputs are incomplete */

/* Largest grid side the core accepts (the Python layer refuses more than 8192). */
#define SKV_MAX_SIDE 65536

int skv_abi_version(void);

/* The projected mesh. uv: nv x 2 float64; faces: nf x 3 int32. */
typedef struct skv_mesh {
    int32_t nv, nf;
    const double *uv;
    const int32_t *faces;
    int32_t width, height;
    int32_t periodic;
} skv_mesh;

/* Distribution of the per-step rotation angle, of size a = f_angle(|d|) (eq. 5.1). */
enum {
    SKV_ANGLE_UNIFORM = 0,      /* uniform in [-a/2, +a/2] (default: a is the spread) */
    SKV_ANGLE_UNIFORM_FULL = 1, /* uniform in [-a, +a] */
    SKV_ANGLE_NORMAL = 2,       /* normal, standard deviation a/2, clamped to [-pi, pi] */
    SKV_ANGLE_SIGN = 3          /* exactly +a or -a with equal probability */
};

enum { SKV_ORDER_RASTER = 0, SKV_ORDER_SHUFFLED = 1 };
enum { SKV_PROFILE_FLAT = 0, SKV_PROFILE_V = 1, SKV_PROFILE_ROUND = 2 };

/* Parameters of one furrow field. The functions (thesis 5.1-5.6 with these defaults):
 *   f_angle(x)   = angle0 + angle1 x                    (1 - 0.4x, radians)
 *   f_length(x)  = len_scale   (length0 + length1 x)    (k_scale (4 + x), pixels)
 *   f_density(x) = width_scale (density0 + density1 x)  (k_scale (1 + 6x))
 *   f_width(x)   = width_scale (width0 + width1 x)      (k_scale x)
 *   f_depth(x)   = depth_scale (depth0 + depth1 x + depth2 x^2)   (0.25 x^2)
 *   f_limit(x)   = floor(limit0 + limit1 x)             (floor(30 - 10x))
 * len_scale / width_scale fold in k_scale and any unit conversion (done by the Python layer). */
typedef struct skv_params {
    double angle0, angle1;
    double length0, length1;
    double density0, density1;
    double width0, width1;
    double depth0, depth1, depth2;
    double limit0, limit1;
    double len_scale, width_scale, depth_scale;
    double min_width;    /* drawn width is at least this (OpenGL lines are >= 1 px wide) */
    int32_t angle_dist;  /* SKV_ANGLE_* */
    int32_t order;       /* SKV_ORDER_* */
    int32_t profile;     /* SKV_PROFILE_* */
    int32_t compensate;  /* 1: x = surface magnitude m, lengths scaled by the mapping (see .c) */
    int32_t centroids;   /* 1: seed at triangle centroids first (steps 2/6) */
    int32_t pixels;      /* 1: then seed at every pixel centre (steps 3/7) */
    int32_t max_segments;/* hard cap on segments per furrow half (>= 1) */
} skv_params;

/* Per-field counters. */
typedef struct skv_stats {
    int64_t furrows;       /* seeds that drew (both halves share one id) */
    int64_t segments;      /* segments drawn */
    int64_t end_furrow;    /* halves that ended on another furrow */
    int64_t end_border;    /* halves that ended on the mesh border */
    int64_t end_limit;     /* halves that ended by N_limit (or the max_segments cap) */
    int64_t end_nodir;     /* halves that ended where |d| = 0 or undefined */
    int64_t seeds_tested;  /* seed points tested against B */
    int64_t covered;       /* skv_rasterize*, stats[0] only: mesh texels lowered (h0 < 1) after step 8 */
    int64_t inside;        /* skv_rasterize*, stats[0] only: mesh texels (faceid >= 0) */
    int64_t cancelled;     /* 1: stopped by the field's cancel flag */
} skv_stats;

/* One field's inputs and work buffers, all caller-owned (n = width*height).
 *   dir:        nv x 2 float64 mapped field vectors (required)
 *   mag:        nv float64 surface magnitudes (required when params.compensate, else may be NULL)
 *   face_scale: nf float64 per-face mean length scale (may be NULL: 1)
 *   faceid:     n int32, from skv_face_ids (read only)
 *   img:        n float32, furrows are min-drawn into it (caller initialises, e.g. to 1)
 *   ids:        n int32 per-pixel furrow id of the centre line, must be zeroed by the caller
 *   mark:       n uint8 buffer B, must be zeroed by the caller. In the raster-order pixel phase B is
 *               no longer updated on the rows the scan has passed (they are never read again), so
 *               at the end B holds every mark that could have stopped a seed, not every mark.
 *   seeds:      optional record of furrow seeds: seeds_cap x 2 float64 (s, t) of furrow id k at
 *               row k-1 (NULL or cap 0: none).
 *   segs:       optional record of the segments drawn, in order: segs_cap x 6 float64 rows
 *               (Ps, Pt, Qs, Qt, +-id, end) with +id for the half along F, -id along -F, and end
 *               0 (continues), 1 (ended on another furrow), 2 (border), 3 (N_limit / cap). */
typedef struct skv_field {
    const double *dir;
    const double *mag;
    const double *face_scale;
    uint64_t seed;
    float *img;
    int32_t *ids;
    uint8_t *mark;
    double *seeds;
    int64_t seeds_cap;
    double *segs;
    int64_t segs_cap;
    /* Optional cancel flag (NULL: none), polled before every seed and every segment (a segment costs
     * microseconds, so a set flag stops the field within about a millisecond): when it reads
     * non-zero the field stops drawing and skv_rasterize* return SKV_ECANCELED. */
    const volatile int32_t *cancel;
} skv_field;

/* Face-id image by painter's order (-1 where no triangle contains the pixel centre). */
int skv_face_ids(const skv_mesh *mesh, int32_t *faceid);

/* Draw one field (sec. 3.3 steps 1-3 or 5-7). faceid from skv_face_ids on the same mesh. */
int skv_draw_field(const skv_mesh *mesh, const int32_t *faceid, const skv_params *params,
                   const skv_field *field, skv_stats *stats);

/* (threads: 1 = serial; 2 = two threads, same results; apply_noise and perturb_normals split rows.)
 * Steps 1-8 for nfields fields (1 or 2) in one call, sharing the point-location structure:
 * computes the face-id image first when compute_faceid (else faceid is read), then, per field,
 * initialises fields[k].img to 1, zeroes fields[k].ids, sets .mark (B) to TRUE exactly outside
 * the mesh (faceid < 0: no furrow starts there) and FALSE inside, draws, and min-merges the image
 * into h0 (fields[0].img may BE h0; later fields' images must not). fields[k].img may be NULL: that
 * field is then min-drawn straight into h0 (the same h0, with no image of its own; such fields are
 * drawn one after the other). Buffers may be shared between fields (ids, mark, and img for k > 0).
 * stats: nfields entries. */
int skv_rasterize(const skv_mesh *mesh, const skv_params *params, int32_t *faceid, int compute_faceid,
                  const skv_field *fields, int nfields, float *h0, skv_stats *stats);

/* h[i] = min(h[i], img[i]) (step 8). */
void skv_min_merge(float *h, const float *img, size_t n);

/* Gutters: for j = 0 .. m-1 in order, texel dst[j] of img (n texels of k floats each) takes the k
 * values of texel src[j]; pairs with an index outside 0 .. n-1 are skipped. Returns 0, or
 * SKV_EINVAL for k < 1, n < 0 or m < 0 (or NULL arrays with texels to copy). */
int skv_gather_texels(float *img, int64_t n, int32_t k, int64_t m, const int64_t *dst, const int64_t *src);

/* Step 9: out[i] = clamp(h0[i] - r_i k_noise, 0, 1) inside the mesh (faceid >= 0), h0[i]
 * elsewhere; r_i uniform in [0,1) from a counter-based hash of (seed, i). out may equal h0. */
void skv_apply_noise(const float *h0, float *out, const int32_t *faceid, size_t n, double k_noise,
                     uint64_t seed, int threads);
/* Two heights' minimum and its noise in one pass: h0[i] = min(ha[i], hb[i]) (a NaN in either gives a
 * NaN, as np.minimum), then out as skv_apply_noise of h0 (h0 and out distinct from ha, hb and each
 * other). Returns the count of h0 below 1 (-1 for a NULL array). */
int64_t skv_min_noise(const float *ha, const float *hb, float *h0, float *out, const int32_t *faceid, size_t n,
                      double k_noise, uint64_t seed, int threads);

/* A reusable point-location structure for one projected mesh (copies uv and faces): build once,
 * rasterize many times (a generate after a parameter change needs no rebuild). */
typedef struct skv_locator skv_locator;
int skv_locator_new(const skv_mesh *mesh, skv_locator **out);
void skv_locator_free(skv_locator *loc);
const skv_mesh *skv_locator_mesh(const skv_locator *loc);
int skv_locator_face_ids(const skv_locator *loc, int32_t *faceid);
/* threads > 1: the two fields are drawn in parallel when they share no buffer (same result). */
int skv_rasterize_loc(const skv_locator *loc, const skv_params *params, int32_t *faceid, int compute_faceid,
                      const skv_field *fields, int nfields, float *h0, skv_stats *stats, int threads);

/* Sec. 4.1, first half: the unperturbed normal map n(s, t): vertex normals (nv x 3 float64, texture
 * frame) interpolated over the triangle faceid names, normalised; (0, 0, 1) outside the mesh.
 * out_base: n x 3 float32. */
int skv_base_normals(const skv_mesh *mesh, const int32_t *faceid, const double *normals, float *out_base,
                     volatile int *cancel);

/* Per-vertex values (nv x k float64, 1 <= k <= 16) interpolated barycentrically at every texel
 * centre of the face in `faceid` (H x W); texels outside every face get 0. With `unit` (k = 3) the
 * result is normalised and the outside is (0, 0, 1): that is skv_base_normals. Writes H x W x k
 * into out_f (float32) or, when out_f is NULL, out_d (float64). cancel (may be NULL): polled every
 * 64 rows; when set the call returns SKV_ECANCELED with the output incomplete (also for the others
 * below that take one). */
int skv_interpolate_vertices(const skv_mesh *mesh, const int32_t *faceid, const double *values, int32_t k,
                             int32_t unit, float *out_f, double *out_d, volatile int *cancel);

/* A normal map in the texture frame turned into object space: each texel's (a, b, c) becomes
 * a e_s + b e_t + c e_n, normalised, with the rows e_s, e_t, e_n of the per-vertex frames (nv x 9
 * float64, rows of 3) interpolated over the face in `faceid` and each normalised; 0 outside the mesh
 * and where the input is not finite.
 * in, out: n x 3 float32 (distinct). threads > 1: two bands of rows (same result). */
int skv_frame_normals(const skv_mesh *mesh, const int32_t *faceid, const double *frames, const float *in,
                      float *out, int threads, volatile int *cancel);

/* The gutters round the charts of a layout: for each texel outside every face (faceid < 0) within
 * `radius` texels (Euclidean, centre to centre) of one inside, the flat index of a nearest inside
 * texel; -1 for inside texels and farther ones. Exact, O(W H): a column pass bounded by radius,
 * then per row the lower envelope of parabolas (Felzenszwalb and Huttenlocher's distance transform);
 * ties go to the smaller column, then the smaller row (on the bundled parts' atlases the very sources
 * SciPy's distance_transform_edt picks).
 * src: W x H int32 (W H <= INT32_MAX). cancel: checked every 64 rows (SKV_ECANCELED, src all -1). */
int skv_gutter_sources(int32_t width, int32_t height, const int32_t *faceid, int32_t radius,
                       volatile int *cancel, int32_t *src);

/* Sec. 4.1, second half: eq. 4.10 with the forward differences of eq. 4.11: dh/ds from the texel to
 * the right, dh/dt from the texel ABOVE (the previous row: t is up); 0 at the image edge, wrapped in
 * s when periodic. k_s, k_t multiply the differences (k_bump, or k_bump times a unit factor).
 * out_world: n x 3 float32 unit normals in the texture frame (NULL: skip); out_tangent: n x 3 in the
 * tangent frame T = (nz, 0, -nx)/|.| (dP/ds), B = n x T, N = n (NULL: skip). Outside the mesh both
 * hold (0, 0, 1). */
int skv_perturb_normals(int32_t width, int32_t height, int32_t periodic, const int32_t *faceid,
                        const float *base, const float *h, double k_s, double k_t, float *out_world,
                        float *out_tangent, int threads, volatile int *cancel);

#endif

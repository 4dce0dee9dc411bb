/* skinviz pattern metrics: binary-image kernels of the skeleton analysis
 * (skinviz/analysis/metrics/skeleton.py holds their definitions and the tables they apply).
 *
 * Plain C99 on caller-owned buffers, no Python: images are row-major H x W uint8 (0 = off,
 * anything else = on), row 0 at the top; outside the image counts as off. */
#ifndef SKINVIZ_SKELETON_H
#define SKINVIZ_SKELETON_H

#include <stddef.h>
#include <stdint.h>

/* The 8-neighbourhood code of every pixel of img (H x W) into out (H x W): bit 0 north, then
 * clockwise (1 north-east, 2 east, 3 south-east, 4 south, 5 south-west, 6 west, 7 north-west).
 * SKV_OK, or SKV_EINVAL for a negative side, a grid over SIZE_MAX bytes or NULL buffers with pixels. */
int skv_neighbour_codes(const uint8_t *img, int32_t height, int32_t width, uint8_t *out);

/* Parallel thinning in place: img (H x W) is first set to 0 / 1; then up to max_iter rounds, each
 * of four sub-iterations d = 0..3 that delete, all at once, the on pixels p with
 * lut[256 d + code(p)] != 0 (code: skv_neighbour_codes of the image before that sub-iteration);
 * it stops after a round that deletes nothing. lut: 4 x 256 bytes.
 * Returns the rounds run (>= 0), or SKV_EINVAL (as above, or max_iter < 0) / SKV_ENOMEM. */
int skv_thin(uint8_t *img, int32_t height, int32_t width, const uint8_t *lut, int32_t max_iter);

/* For each on pixel p of at (H x W uint8), in row-major order: hi = the largest label of lab
 * (H x W int32) in p's 3 x 3 neighbourhood, at least 0 (outside the image counts as 0), and lo =
 * the smallest positive one (INT32_MAX where none). hi, lo: n entries, n = the on pixels of at.
 * SKV_OK, or SKV_EINVAL for bad sides / NULL buffers or when at has other than n on pixels (then
 * nothing past n entries is written). */
int skv_neighbour_labels(const int32_t *lab, const uint8_t *at, int32_t height, int32_t width, int32_t *hi,
                         int32_t *lo, size_t n);

#endif

/* skinviz pattern metrics: separable correlation of float64 images with edge extension, the
 * structure tensor's Gaussian derivatives (skinviz/analysis/metrics/orientation.py holds the
 * weights and the definition). Plain C99 on caller-owned buffers, no Python. */
#ifndef SKINVIZ_GAUSS_H
#define SKINVIZ_GAUSS_H

#include <stdint.h>

/* Correlate img (H x W float64, row-major) with weights w (2 r + 1 of them) along one axis
 * (axis 0: down the columns, 1: along the rows) into out (H x W; not img), reading past the
 * image's edge the edge's value: out[i] = sum_k w[r + k] img[clamp(i + k)], summed as
 *   sym > 0 (w symmetric):      w[r] x[0], then + (x[-j] + x[j]) w[r - j] for j = r, r-1, ..., 1;
 *   sym < 0 (antisymmetric):    w[r] x[0], then + (x[-j] - x[j]) w[r - j] for j = r, ..., 1;
 *   sym = 0:                    w[2r] x[r], then + x[k] w[r + k] for k = -r, ..., r - 1.
 * SKV_OK, or SKV_EINVAL for a negative side or radius, an axis other than 0 / 1, a grid over
 * SIZE_MAX items, or NULL buffers with pixels. */
int skv_correlate_axis(const double *img, int32_t height, int32_t width, int axis, const double *w, int32_t r,
                       int sym, double *out);

#endif

/* Separable correlation with edge extension (contract in gauss.h). */
#include <stddef.h>
#include "furrows.h"
#include "gauss.h"

static size_t clampi(ptrdiff_t i, size_t n) { return i < 0 ? 0 : (size_t)i >= n ? n - 1 : (size_t)i; }

int skv_correlate_axis(const double *img, int32_t height, int32_t width, int axis, const double *w, int32_t r,
                       int sym, double *out) {
    if (height < 0 || width < 0 || r < 0 || (axis != 0 && axis != 1) || !w) return SKV_EINVAL;
    if (height == 0 || width == 0) return SKV_OK;
    if ((size_t)height > SIZE_MAX / sizeof(double) / (size_t)width || !img || !out) return SKV_EINVAL;
    size_t H = (size_t)height, W = (size_t)width;
    const double *f = w + r; /* f[k], k = -r..r */
    if (axis == 0) { /* row i of out from rows i - r .. i + r, element by element in the stated order */
        for (size_t i = 0; i < H; i++) {
            double *o = out + i * W;
            if (sym != 0) {
                const double *x0 = img + i * W;
                for (size_t c = 0; c < W; c++) o[c] = x0[c] * f[0];
                for (ptrdiff_t j = r; j >= 1; j--) {
                    const double *a = img + clampi((ptrdiff_t)i - j, H) * W, *b = img + clampi((ptrdiff_t)i + j, H) * W;
                    double fj = f[-j];
                    if (sym > 0)
                        for (size_t c = 0; c < W; c++) o[c] += (a[c] + b[c]) * fj;
                    else
                        for (size_t c = 0; c < W; c++) o[c] += (a[c] - b[c]) * fj;
                }
            } else {
                const double *xr = img + clampi((ptrdiff_t)i + r, H) * W;
                for (size_t c = 0; c < W; c++) o[c] = xr[c] * f[r];
                for (ptrdiff_t k = -r; k < r; k++) {
                    const double *a = img + clampi((ptrdiff_t)i + k, H) * W;
                    double fk = f[k];
                    for (size_t c = 0; c < W; c++) o[c] += a[c] * fk;
                }
            }
        }
        return SKV_OK;
    }
    for (size_t i = 0; i < H; i++) {
        const double *x = img + i * W;
        double *o = out + i * W;
        for (size_t c = 0; c < W; c++) {
            double acc;
            if (sym != 0) {
                acc = x[c] * f[0];
                for (ptrdiff_t j = r; j >= 1; j--) {
                    double a = x[clampi((ptrdiff_t)c - j, W)], b = x[clampi((ptrdiff_t)c + j, W)];
                    acc += (sym > 0 ? a + b : a - b) * f[-j];
                }
            } else {
                acc = x[clampi((ptrdiff_t)c + r, W)] * f[r];
                for (ptrdiff_t k = -r; k < r; k++) acc += x[clampi((ptrdiff_t)c + k, W)] * f[k];
            }
            o[c] = acc;
        }
    }
    return SKV_OK;
}

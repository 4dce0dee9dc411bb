/* Binary-image kernels of the skeleton analysis: neighbourhood codes and parallel thinning
 * (contract in skeleton.h). */
#include <stdlib.h>
#include "furrows.h"
#include "skeleton.h"

static int grid_ok(const void *a, const void *b, int32_t height, int32_t width) {
    if (height < 0 || width < 0) return 0;
    if (height == 0 || width == 0) return 1;
    if ((size_t)height > SIZE_MAX / (size_t)width) return 0;
    return a != NULL && b != NULL;
}

/* The code of pixel (r, c); img holds 0 / 1. */
static inline unsigned code_at(const uint8_t *img, size_t height, size_t width, size_t r, size_t c) {
    const uint8_t *p = img + r * width + c;
    int up = r > 0, down = r + 1 < height, left = c > 0, right = c + 1 < width;
    unsigned k = 0;
    if (up) {
        const uint8_t *q = p - width;
        k |= (unsigned)(q[0] != 0);
        if (right) k |= (unsigned)(q[1] != 0) << 1;
        if (left) k |= (unsigned)(q[-1] != 0) << 7;
    }
    if (right) k |= (unsigned)(p[1] != 0) << 2;
    if (left) k |= (unsigned)(p[-1] != 0) << 6;
    if (down) {
        const uint8_t *q = p + width;
        k |= (unsigned)(q[0] != 0) << 4;
        if (right) k |= (unsigned)(q[1] != 0) << 3;
        if (left) k |= (unsigned)(q[-1] != 0) << 5;
    }
    return k;
}

int skv_neighbour_codes(const uint8_t *img, int32_t height, int32_t width, uint8_t *out) {
    if (!grid_ok(img, out, height, width)) return SKV_EINVAL;
    size_t H = (size_t)height, W = (size_t)width;
    for (size_t r = 0; r < H; r++)
        for (size_t c = 0; c < W; c++) out[r * W + c] = (uint8_t)code_at(img, H, W, r, c);
    return SKV_OK;
}

int skv_thin(uint8_t *img, int32_t height, int32_t width, const uint8_t *lut, int32_t max_iter) {
    if (!grid_ok(img, lut, height, width) || max_iter < 0) return SKV_EINVAL;
    size_t H = (size_t)height, W = (size_t)width, n = H * W, count = 0;
    for (size_t i = 0; i < n; i++) {
        img[i] = img[i] != 0;
        count += img[i];
    }
    if (count == 0) return max_iter > 0 ? 1 : 0;
    /* the on pixels (a pixel once deleted never comes back), and those a sub-iteration deletes */
    size_t *on = malloc(count * sizeof *on), *del = malloc(count * sizeof *del);
    if (!on || !del) {
        free(on);
        free(del);
        return SKV_ENOMEM;
    }
    size_t m = 0;
    for (size_t i = 0; i < n; i++)
        if (img[i]) on[m++] = i;
    int32_t rounds = 0;
    while (rounds < max_iter) {
        rounds++;
        int changed = 0;
        for (int d = 0; d < 4; d++) {
            const uint8_t *table = lut + 256 * d;
            size_t nd = 0;
            for (size_t j = 0; j < m; j++) {
                size_t i = on[j];
                if (table[code_at(img, H, W, i / W, i % W)]) del[nd++] = i;
            }
            if (nd == 0) continue;
            changed = 1;
            for (size_t j = 0; j < nd; j++) img[del[j]] = 0;
            size_t k = 0;
            for (size_t j = 0; j < m; j++)
                if (img[on[j]]) on[k++] = on[j];
            m = k;
        }
        if (!changed) break;
    }
    free(on);
    free(del);
    return rounds;
}

int skv_neighbour_labels(const int32_t *lab, const uint8_t *at, int32_t height, int32_t width, int32_t *hi,
                         int32_t *lo, size_t n) {
    if (!grid_ok(lab, at, height, width) || (n > 0 && (!hi || !lo))) return SKV_EINVAL;
    size_t H = (size_t)height, W = (size_t)width, k = 0;
    for (size_t r = 0; r < H; r++) {
        size_t r0 = r > 0 ? r - 1 : 0, r1 = r + 1 < H ? r + 1 : r;
        for (size_t c = 0; c < W; c++) {
            if (!at[r * W + c]) continue;
            if (k == n) return SKV_EINVAL;
            size_t c0 = c > 0 ? c - 1 : 0, c1 = c + 1 < W ? c + 1 : c;
            /* the neighbourhood's outside pixels count as 0: they lower no maximum below 0 and are
             * no positive label */
            int32_t h = 0, l = INT32_MAX;
            for (size_t rr = r0; rr <= r1; rr++)
                for (size_t cc = c0; cc <= c1; cc++) {
                    int32_t v = lab[rr * W + cc];
                    if (v > h) h = v;
                    if (v > 0 && v < l) l = v;
                }
            hi[k] = h;
            lo[k] = l;
            k++;
        }
    }
    return k == n ? SKV_OK : SKV_EINVAL;
}

/* What the fuzz drivers share: a seeded splitmix64 stream, draws of ordinary and special values,
 * checked allocation, a monotonic clock and the alarm that turns a hang into a finding.
 * Define FUZZ_NAME (the driver's name, a string literal) before including this file. */
#ifndef SKINVIZ_FUZZ_COMMON_H
#define SKINVIZ_FUZZ_COMMON_H

#include <math.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

/* A run that overstays its time by far is a finding too (a hang or pathological slowness). */
static void on_alarm(int sig) {
    (void)sig;
    static const char msg[] = FUZZ_NAME ": FINDING: one iteration ran far past the time budget (hang?)\n";
    if (write(2, msg, sizeof msg - 1) < 0) { /* nothing more to do */ }
    _exit(3);
}

static uint64_t rs;
static uint64_t rnd(void) {
    uint64_t z = (rs += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}
static double unif(void) { return (double)(rnd() >> 11) * (1.0 / 9007199254740992.0); }
static int irange(int lo, int hi) { return lo + (int)(rnd() % (uint64_t)(hi - lo + 1)); }

/* NaN, infinities, zeros, huge and tiny values */
static double special(void) {
    static const double v[] = {NAN, INFINITY, -INFINITY, 0.0, 1e300, -1e300, 1e-300, 1e12, -0.0, 4e18};
    return v[rnd() % 10];
}

/* mostly uniform in [lo, hi], special with probability pct_special % */
static double val(double lo, double hi, int pct_special) {
    return (int)(rnd() % 100) < pct_special ? special() : lo + (hi - lo) * unif();
}

static void *xmalloc(size_t n) {
    void *p = malloc(n ? n : 1);
    if (!p) { fprintf(stderr, "out of memory\n"); exit(2); }
    return p;
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

#endif

#!/usr/bin/env bash
# Build the furrow core with AddressSanitizer + UndefinedBehaviorSanitizer and fuzz it with random
# meshes (and the metrics' kernels, skeleton.c and gauss.c, with random images) for a bounded time
# (default 30 s, at most 60), split between the thesis rasterizer's driver (fuzz_furrows.c) and
# the surface tracer/rasteriser's (fuzz_surface.c), the latter also under ThreadSanitizer.
# Usage: tests/fuzz/run_asan.sh [SECONDS] [SEED]
# Exit status 0: no finding. Uses $CC (default: gcc, else clang; either needs its sanitizer runtime).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
secs="${1:-30}"
if [ "$secs" -gt 60 ]; then secs=60; fi
seed="${2:-$(date +%s)}"
cc="${CC:-$(command -v gcc || command -v clang)}"
out="${TMPDIR:-/tmp}/skinviz-fuzz-$$"
mkdir -p "$out"
trap 'rm -rf "$out"' EXIT
"$cc" -std=c99 -O1 -g -fno-omit-frame-pointer -Wall -Wextra \
  -fsanitize=address,undefined,float-cast-overflow -fno-sanitize-recover=all \
  -I"$root/skinviz/wrinkles/_furrows" "$root/skinviz/wrinkles/_furrows/furrows.c" \
  "$root/skinviz/wrinkles/_furrows/skeleton.c" \
  "$root/skinviz/wrinkles/_furrows/gauss.c" "$here/fuzz_furrows.c" -lm -o "$out/fuzz_furrows"
"$cc" -std=c99 -O1 -g -fno-omit-frame-pointer -Wall -Wextra -pthread \
  -fsanitize=address,undefined,float-cast-overflow -fno-sanitize-recover=all \
  -I"$root/skinviz/wrinkles/_furrows" "$root/skinviz/wrinkles/_furrows/surface.c" \
  "$root/skinviz/wrinkles/_furrows/surface_trace.c" "$root/skinviz/wrinkles/_furrows/surface_raster.c" \
  "$here/fuzz_surface.c" -lm -o "$out/fuzz_surface"
# ThreadSanitizer on the surface driver too (the drawer's two threads: skv_surf_trace_draw), where the
# compiler has its runtime; a fifth of the time
tsan=0
if "$cc" -std=c99 -O1 -g -pthread -fsanitize=thread -I"$root/skinviz/wrinkles/_furrows" \
     "$root/skinviz/wrinkles/_furrows/surface.c" "$root/skinviz/wrinkles/_furrows/surface_trace.c" \
     "$root/skinviz/wrinkles/_furrows/surface_raster.c" "$here/fuzz_surface.c" -lm -o "$out/fuzz_surface_tsan" 2>/dev/null; then tsan=$((secs / 5)); fi
half=$(((secs - tsan) / 2))
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=0:halt_on_error=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
timeout --kill-after=5 $((half + 90)) "$out/fuzz_furrows" "$half" "$seed"
timeout --kill-after=5 $((secs - tsan - half + 90)) "$out/fuzz_surface" "$((secs - tsan - half))" "$seed"
if [ "$tsan" -gt 0 ]; then
  echo "ThreadSanitizer:"
  TSAN_OPTIONS="halt_on_error=1" timeout --kill-after=5 $((tsan + 90)) "$out/fuzz_surface_tsan" "$tsan" "$seed"
else
  echo "ThreadSanitizer: skipped (no runtime for $cc)"
fi

"""Builds the generated C codec (`protocol/c/`) with the system C compiler and drives its
streaming decoder through ctypes: for the differential tests and the benchmarks, not for the
firmware (which compiles `protocol/c/aecom_protocol.c` into its own build).
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

from protocol.framing import MAX_FRAME_SIZE
from protocol.generate_c import C_DIR, SOURCE, STATS_FIELDS
from protocol.messages import MESSAGES_BY_ID

_MAX_VALUES = max(len(cls.VALUE_MIN) for cls in MESSAGES_BY_ID.values())

#: the flags the C codec must be clean under
STRICT_CFLAGS = ("-Wall", "-Wextra", "-Werror", "-std=c99", "-pedantic")
#: the Cortex-M build (compile only)
ARM_CFLAGS = ("-mcpu=cortex-m4", "-mthumb", "-O2", *STRICT_CFLAGS)
#: the only undefined symbols the codec may reference (no heap, nothing else of libc)
ALLOWED_EXTERNALS = frozenset({"memcpy", "memmove", "memset"})

HARNESS_C = r"""
/* ctypes harness around one aecom_decoder_t (tests and benchmarks only). */
#include "aecom_protocol.h"

static aecom_decoder_t dec;
static aecom_frame_t frame;

void h_init(void) { aecom_decoder_init(&dec); }
void h_reset(void) { aecom_decoder_reset(&dec); }
const aecom_decoder_stats_t *h_stats(void) { return &dec.stats; }

/* Consumes all of data; per frame writes seq, id, value count, values into out. Returns the
 * number of int64 written, or -1 if out is too small. */
long h_feed_values(const uint8_t *data, size_t n, int64_t *out, size_t cap)
{
    size_t used, w = 0;
    while (aecom_decoder_next(&dec, data, n, &used, &frame)) {
        int c;
        data += used;
        n -= used;
        if (w + 3 + AECOM_MAX_VALUES > cap) {
            return -1;
        }
        out[w++] = frame.seq;
        out[w++] = frame.id;
        c = aecom_get_values(frame.id, &frame.msg, out + w + 1);
        out[w] = c;
        w += 1 + (size_t)c;
    }
    return (long)w;
}

/* Consumes all of data in one call (no callback): the number of frames. */
size_t h_feed_count(const uint8_t *data, size_t n)
{
    return aecom_decoder_feed(&dec, data, n, NULL, NULL);
}

/* One frame: the offset after it, or -1 when data[off..n) held no more complete frame. */
long h_next(const uint8_t *data, size_t n, size_t off)
{
    size_t used;
    if (aecom_decoder_next(&dec, data + off, n - off, &used, &frame)) {
        return (long)(off + used);
    }
    return -1;
}
"""

BENCH_C = r"""
/* Pure-C decode loop over a capture file: prints frames, bytes, seconds of the best run. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "aecom_protocol.h"

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static size_t sink;

static void on_frame(void *ctx, const aecom_frame_t *f)
{
    (void)ctx;
    sink += f->seq;
}

int main(int argc, char **argv)
{
    FILE *fh;
    long size;
    uint8_t *data;
    int reps, r, k;
    double best = 1e30;
    size_t frames = 0;
    if (argc != 3) {
        fprintf(stderr, "usage: bench_c CAPTURE REPEATS\n");
        return 2;
    }
    fh = fopen(argv[1], "rb");
    if (fh == NULL) {
        fprintf(stderr, "bench_c: cannot open %s\n", argv[1]);
        return 2;
    }
    fseek(fh, 0, SEEK_END);
    size = ftell(fh);
    fseek(fh, 0, SEEK_SET);
    data = malloc((size_t)size);
    if (data == NULL || fread(data, 1, (size_t)size, fh) != (size_t)size) {
        fprintf(stderr, "bench_c: cannot read %s\n", argv[1]);
        return 2;
    }
    fclose(fh);
    reps = atoi(argv[2]);
    for (r = 0; r < 5; r++) {
        double t0 = now_s(), dt;
        for (k = 0; k < reps; k++) {
            aecom_decoder_t dec;
            aecom_decoder_init(&dec);
            frames = aecom_decoder_feed(&dec, data, (size_t)size, on_frame, NULL);
        }
        dt = now_s() - t0;
        if (dt < best) {
            best = dt;
        }
    }
    printf("%zu %ld %.9f %d %zu\n", frames, size, best, reps, sink & 1u);
    free(data);
    return 0;
}
"""


class Stats(ctypes.Structure):
    """aecom_decoder_stats_t."""

    _fields_ = [(name, ctypes.c_uint32) for name in STATS_FIELDS]


def compiler(name: str = "gcc") -> str | None:
    """The path of the C compiler `name`, or None when it is not installed."""
    return shutil.which(name)


def _run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}")


def compile_object(out_dir: Path, cc: str, flags: tuple[str, ...] = ("-O2", *STRICT_CFLAGS)
                   ) -> Path:
    """protocol/c/aecom_protocol.c compiled to an object file (`cc -c`)."""
    obj = out_dir / f"aecom_protocol.{Path(cc).name}.o"
    _run([cc, *flags, "-c", str(SOURCE), "-o", str(obj)])
    return obj


def build_shared(out_dir: Path, cc: str = "gcc") -> Path:
    """The codec plus the ctypes harness as a shared library, strict flags, -O2."""
    harness = out_dir / "harness.c"
    harness.write_text(HARNESS_C)
    lib = out_dir / "libaecom_harness.so"
    _run([cc, "-O2", *STRICT_CFLAGS, "-shared", "-fPIC", "-I", str(C_DIR), str(SOURCE),
          str(harness), "-o", str(lib)])
    return lib


def build_program(out_dir: Path, name: str, source: str, cc: str = "gcc",
                  flags: tuple[str, ...] = ("-O2", *STRICT_CFLAGS)) -> Path:
    """A C program (`source`) linked with the codec."""
    src = out_dir / f"{name}.c"
    src.write_text(source)
    exe = out_dir / name
    _run([cc, *flags, "-I", str(C_DIR), str(src), str(SOURCE), "-o", str(exe)])
    return exe


def undefined_symbols(obj: Path) -> set[str] | None:
    """The undefined symbols of an object file (`nm -u`), or None without nm."""
    nm = shutil.which("nm")
    if nm is None:
        return None
    proc = subprocess.run([nm, "-u", str(obj)], capture_output=True, text=True, check=True)
    return {line.split()[-1] for line in proc.stdout.splitlines() if line.strip()}


class CDecoder:
    """The C streaming decoder behind the harness (one per loaded library)."""

    def __init__(self, lib_path: Path) -> None:
        lib = ctypes.CDLL(str(lib_path))
        lib.h_stats.restype = ctypes.POINTER(Stats)
        lib.h_feed_values.restype = ctypes.c_long
        lib.h_feed_values.argtypes = [ctypes.c_char_p, ctypes.c_size_t,
                                      ctypes.POINTER(ctypes.c_int64), ctypes.c_size_t]
        lib.h_feed_count.restype = ctypes.c_size_t
        lib.h_feed_count.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
        lib.h_next.restype = ctypes.c_long
        lib.h_next.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_size_t]
        self.lib = lib
        lib.h_init()

    def init(self) -> None:
        """A fresh decoder: counters zero."""
        self.lib.h_init()

    def reset(self) -> None:
        """aecom_decoder_reset: forgets buffered bytes and the sequence history."""
        self.lib.h_reset()

    def feed(self, data: bytes) -> list[tuple[int, int, tuple[int, ...]]]:
        """The frames of `data` as (seq, id, values)."""
        # a frame is at least 7 bytes and takes at most 3 + AECOM_MAX_VALUES entries
        cap = 64 + (len(data) + 2 * MAX_FRAME_SIZE) // 7 * (3 + _MAX_VALUES)
        out = (ctypes.c_int64 * cap)()
        w = self.lib.h_feed_values(data, len(data), out, cap)
        if w < 0:
            raise RuntimeError("h_feed_values: output buffer too small")
        frames = []
        k = 0
        while k < w:
            seq, mid, count = out[k], out[k + 1], out[k + 2]
            frames.append((seq, mid, tuple(out[k + 3:k + 3 + count])))
            k += 3 + count
        return frames

    def feed_count(self, data: bytes) -> int:
        """Consumes `data` in one C call; the number of frames."""
        return int(self.lib.h_feed_count(data, len(data)))

    def feed_per_frame(self, data: bytes) -> int:
        """Consumes `data` with one C call per frame; the number of frames."""
        nxt = self.lib.h_next
        n = len(data)
        off = 0
        count = 0
        while True:
            off = nxt(data, n, off)
            if off < 0:
                return count
            count += 1

    def stats(self) -> dict[str, int]:
        """The counters, named as protocol.framing.DecoderStats'."""
        s = self.lib.h_stats().contents
        return {name: int(getattr(s, name)) for name in STATS_FIELDS}

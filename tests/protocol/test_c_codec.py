"""The generated C codec (protocol/c/): strict builds, the golden vectors, and the C streaming
decoder against the Python one on the same damaged streams (same frames, same counters).

Needs gcc (skipped with a one-line reason without it, unless AECOM_REQUIRE_C=1, as in CI, which
makes a missing compiler a failure); the Cortex-M build needs arm-none-eabi-gcc likewise.
"""

from __future__ import annotations

import json
import os
import random
import re
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import c_harness
from protocol import messages as m
from protocol.base import Message
from protocol.catalogue import FIELD_TYPES, load_catalogue
from protocol.framing import MAX_FRAME_SIZE, StreamDecoder, encode_frame
from protocol.generate_c import HEADER, SOURCE, STATS_FIELDS

ROOT = Path(__file__).resolve().parents[2]
VECTORS = ROOT / "protocol" / "vectors" / "golden.json"
CAPTURE = ROOT / "tests" / "fixtures" / "demo_board_tx.bin"
REQUIRE_C = os.environ.get("AECOM_REQUIRE_C") == "1"


def _need(tool: str) -> str:
    path = c_harness.compiler(tool)
    if path is None:
        reason = f"{tool} not found: the C codec is not built (AECOM_REQUIRE_C=1 makes this fail)"
        if REQUIRE_C:
            pytest.fail(reason)
        pytest.skip(reason)
    return path


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("c_codec")


@pytest.fixture(scope="module")
def gcc() -> str:
    return _need("gcc")


@pytest.fixture(scope="module")
def cdec(gcc: str, build_dir: Path) -> c_harness.CDecoder:
    return c_harness.CDecoder(c_harness.build_shared(build_dir, gcc))


# ------------------------------------------------------------------------------------------------
# builds
# ------------------------------------------------------------------------------------------------

def test_strict_host_build_uses_no_heap_and_only_string_h(gcc: str, build_dir: Path) -> None:
    obj = c_harness.compile_object(build_dir, gcc)
    undefined = c_harness.undefined_symbols(obj)
    if undefined is not None:
        assert undefined <= c_harness.ALLOWED_EXTERNALS, undefined
    for path in (HEADER, SOURCE):
        includes = set(re.findall(r'#include\s+[<"]([^>"]+)[>"]', path.read_text()))
        assert includes <= {"stdint.h", "stddef.h", "string.h", "aecom_protocol.h"}, includes
    assert "malloc" not in SOURCE.read_text()


def test_cortex_m4_build(build_dir: Path) -> None:
    arm = _need("arm-none-eabi-gcc")
    obj = c_harness.compile_object(build_dir, arm, c_harness.ARM_CFLAGS)
    arm_nm = c_harness.compiler("arm-none-eabi-nm")
    if arm_nm is not None:
        out = subprocess.run([arm_nm, "-u", str(obj)], capture_output=True, text=True,
                             check=True).stdout
        assert {ln.split()[-1] for ln in out.splitlines() if ln.strip()} \
            <= c_harness.ALLOWED_EXTERNALS


# ------------------------------------------------------------------------------------------------
# the golden vectors, the constants and the range checks, in C
# ------------------------------------------------------------------------------------------------

def _c_int(v: int) -> str:
    return f"INT64_C({v})"


def _golden_program() -> str:
    """A C test program with every golden vector, the catalogue's numbers and its range cases
    written in: decode, compare the values, re-encode, compare the bytes."""
    cat = load_catalogue()
    doc = json.loads(VECTORS.read_text())
    lines = ['#include <stdio.h>', '#include "aecom_protocol.h"', "",
             "static int failures;",
             "#define CHECK(c) do { if (!(c)) { failures++; "
             'printf("FAIL line %d: %s\\n", __LINE__, #c); } } while (0)', "",
             "struct vec { uint8_t id, seq; int len; const char *hex; int n; "
             "int64_t values[AECOM_MAX_VALUES]; };",
             "static const struct vec VECS[] = {"]
    for v in doc["vectors"]:
        cls = m.MESSAGES_BY_ID[v["id"]]
        values = cls(**v["fields"])
        lines.append(f'    {{{v["id"]}, {v["seq"]}, {len(v["hex"]) // 2}, "{v["hex"]}", '
                     f'{len(values)}, {{{", ".join(_c_int(x) for x in values)}}}}},')
    lines += ["};", "",
              "/* (id, value index, bad value, field index): encode must refuse it */",
              "struct bad { uint8_t id; int index; int64_t value; int field; };",
              "static const struct bad BADS[] = {"]
    n_bad = 0
    for msg in cat.messages:
        cls = m.MESSAGES_BY_ID[msg.id]
        k = 0
        for fi, f in enumerate(msg.fields):
            _, _, tmin, tmax = FIELD_TYPES[f.type]
            for _ in range(f.count):
                for bad, ok in ((f.min - 1, f.min > tmin), (f.max + 1, f.max < tmax)):
                    if ok:
                        lines.append(f"    {{{msg.id}, {k}, {_c_int(bad)}, {fi}}},")
                        n_bad += 1
                k += 1
    lines += ["    {0, 0, 0, 0}", "};", f"#define N_BAD {n_bad}", "",
              "static int hexval(char c) { return c <= '9' ? c - '0' : c - 'a' + 10; }", "",
              "int main(void)", "{",
              "    size_t i, used;", "    int k;",
              "    uint8_t frame[AECOM_MAX_FRAME_SIZE], out[AECOM_MAX_FRAME_SIZE];",
              "    static uint8_t stream[sizeof VECS / sizeof VECS[0] * AECOM_MAX_FRAME_SIZE];",
              "    size_t stream_len = 0;",
              "    int64_t got[AECOM_MAX_VALUES];",
              "    aecom_decoder_t dec;", "    aecom_frame_t f;", "    aecom_message_t msg;",
              '    CHECK(aecom_crc16((const uint8_t *)"123456789", 9) == 0x6F91u);',
              "    CHECK(aecom_crc16((const uint8_t *)\"123456789\", 9) == AECOM_CRC_CHECK);",
              f"    CHECK(AECOM_SCHEMA_HASH == UINT32_C(0x{cat.schema_hash:08X}));",
              f"    CHECK(AECOM_PROTOCOL_VERSION_MAJOR == {cat.version_major});",
              f"    CHECK(AECOM_PROTOCOL_VERSION_MINOR == {cat.version_minor});",
              f"    CHECK(AECOM_MAGIC == 0x{cat.magic:02X});",
              f"    CHECK(AECOM_MAX_PAYLOAD_SIZE == {cat.max_payload_size});"]
    for p in cat.parameter_limits:
        u = p.name.upper()
        lines += [f"    CHECK(AECOM_PARAM_{u}_DEFAULT == {p.default});",
                  f"    CHECK(AECOM_PARAM_{u}_MIN == {p.min});",
                  f"    CHECK(AECOM_PARAM_{u}_MAX == {p.max});"]
    for c in cat.constants:
        lines.append(f"    CHECK({'AECOM_' + c.name} == {c.value});")
    for e in cat.enums:
        for mem in e.members:
            value = f"(UINT32_C(1) << {mem.value})" if e.kind == "flags" else str(mem.value)
            lines.append(f"    CHECK(AECOM_{e.name.upper()}_{mem.name} == {value});")
    for mid in range(256):
        cls2 = m.MESSAGES_BY_ID.get(mid)
        if cls2 is None:
            lines.append(f"    CHECK(aecom_payload_size({mid}) == AECOM_E_ID);")
            lines.append(f"    CHECK(aecom_message_name({mid}) == NULL);")
        else:
            direction = ("AECOM_DIR_BOARD_TO_HOST" if cls2.DIRECTION.value == "board_to_host"
                         else "AECOM_DIR_HOST_TO_BOARD")
            lines += [f"    CHECK(aecom_payload_size({mid}) == {cls2.PAYLOAD_SIZE});",
                      f"    CHECK(aecom_value_count({mid}) == {len(cls2.VALUE_MIN)});",
                      f"    CHECK(aecom_direction({mid}) == {direction});"]
    lines += [
        "    for (i = 0; i < sizeof VECS / sizeof VECS[0]; i++) {",
        "        const struct vec *v = &VECS[i];",
        "        for (k = 0; k < v->len; k++) {",
        "            frame[k] = (uint8_t)(hexval(v->hex[2 * k]) * 16 + hexval(v->hex[2 * k + 1]));",
        "            stream[stream_len++] = frame[k];",
        "        }",
        "        /* decode: exactly this frame, these values */",
        "        aecom_decoder_init(&dec);",
        "        CHECK(aecom_decoder_next(&dec, frame, (size_t)v->len, &used, &f) == 1);",
        "        CHECK(used == (size_t)v->len && f.id == v->id && f.seq == v->seq);",
        "        CHECK(aecom_get_values(f.id, &f.msg, got) == v->n);",
        "        for (k = 0; k < v->n; k++) {",
        "            if (got[k] != v->values[k]) {",
        '                printf("vector %d value %d: %lld != %lld\\n", (int)i, k,',
        "                       (long long)got[k], (long long)v->values[k]);",
        "                failures++;",
        "            }",
        "        }",
        "        CHECK(aecom_bad_field(f.id, &f.msg) == AECOM_NO_BAD_FIELD);",
        "        CHECK(dec.stats.frames_ok == 1 && dec.stats.garbage_bytes == 0);",
        "        /* encode from the values: the same bytes */",
        "        CHECK(aecom_set_values(v->id, v->values, &msg) == v->n);",
        "        CHECK(aecom_encode(v->id, &msg, v->seq, out, sizeof out) == v->len);",
        "        for (k = 0; k < v->len; k++) {",
        "            if (out[k] != frame[k]) {",
        '                printf("vector %d byte %d: %02x != %02x\\n", (int)i, k, out[k], '
        "frame[k]);",
        "                failures++;",
        "                break;",
        "            }",
        "        }",
        "        CHECK(aecom_encode(v->id, &msg, v->seq, out, (size_t)v->len - 1) == "
        "AECOM_E_SPACE);",
        "        CHECK(aecom_decode(v->id, frame + 4, (size_t)v->len - 7, &msg) == "
        "AECOM_E_LENGTH);",
        "        CHECK(aecom_crc16(frame, (size_t)v->len) == 0);",
        "    }",
        "    /* all vectors back to back, a byte per call */",
        "    aecom_decoder_init(&dec);",
        "    k = 0;",
        "    for (i = 0; i < stream_len; i++) {",
        "        size_t off = 0;",
        "        while (aecom_decoder_next(&dec, stream + i + off, 1 - off, &used, &f)) {",
        "            off += used;",
        "            CHECK(f.id == VECS[k].id && f.seq == VECS[k].seq);",
        "            k++;",
        "        }",
        "    }",
        "    CHECK(k == (int)(sizeof VECS / sizeof VECS[0]));",
        "    CHECK(dec.stats.bytes_in == stream_len && dec.stats.garbage_bytes == 0);",
        "    /* out-of-range values: refused, naming the field */",
        "    for (i = 0; i < N_BAD; i++) {",
        "        const struct bad *b = &BADS[i];",
        "        int64_t vals[AECOM_MAX_VALUES];",
        "        int n = aecom_value_count(b->id);",
        "        for (k = 0; k < (int)(sizeof VECS / sizeof VECS[0]); k++) {",
        "            if (VECS[k].id == b->id) {",
        "                break;",
        "            }",
        "        }",
        "        memcpy(vals, VECS[k].values, sizeof vals);",
        "        vals[b->index] = b->value;",
        "        CHECK(aecom_set_values(b->id, vals, &msg) == n);",
        "        CHECK(aecom_bad_field(b->id, &msg) == b->field);",
        "        CHECK(aecom_encode(b->id, &msg, 0, out, sizeof out) == AECOM_E_RANGE);",
        "    }",
        "    /* the hardware limits */",
        "    aecom_parameter_defaults(&msg.set_parameters);",
        "    CHECK(aecom_set_parameters_beyond_limits(&msg.set_parameters) == AECOM_NO_BAD_FIELD);",
        "    msg.set_parameters.torque_ceiling = AECOM_PARAM_TORQUE_CEILING_MAX + 1;",
        "    CHECK(aecom_set_parameters_beyond_limits(&msg.set_parameters) == 1);",
        "    CHECK(aecom_set_parameters_bad_field(&msg.set_parameters) == AECOM_NO_BAD_FIELD);",
        '    printf("%d vectors, %d range cases, %d failures\\n",',
        "           (int)(sizeof VECS / sizeof VECS[0]), N_BAD, failures);",
        "    return failures != 0;",
        "}",
    ]
    text = "\n".join(lines) + "\n"
    return text.replace('#include <stdio.h>', '#include <stdio.h>\n#include <string.h>')


def test_golden_vectors_decode_and_reencode_in_c(gcc: str, build_dir: Path) -> None:
    exe = c_harness.build_program(build_dir, "golden", _golden_program(), gcc)
    proc = subprocess.run([str(exe)], capture_output=True, text=True, check=False)
    n_vectors = len(json.loads(VECTORS.read_text())["vectors"])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.strip().startswith(f"{n_vectors} vectors,"), proc.stdout
    assert proc.stdout.strip().endswith(" 0 failures"), proc.stdout


# ------------------------------------------------------------------------------------------------
# differential: the C decoder against the Python one
# ------------------------------------------------------------------------------------------------

def _py_frames(dec: StreamDecoder, data: bytes) -> list[tuple[int, int, tuple[int, ...]]]:
    return [(seq, msg.MSG_ID, tuple(msg)) for seq, msg in dec.feed(data)]


def _random_message(rng: random.Random) -> Message:
    cls = rng.choice(list(m.MESSAGES_BY_ID.values()))
    return cls.from_values([rng.randint(lo, hi) for lo, hi in
                            zip(cls.VALUE_MIN, cls.VALUE_MAX, strict=True)])


def damaged_stream(rng: random.Random, n_items: int) -> Iterator[bytes]:
    """Frames of every message (sequence mostly in order, some jumps), with garbage, 0xA5
    runs, false headers (oversize, unknown id, bad length, long claims), bit flips, cut and
    inserted bytes: every decoder counter gets hit."""
    seq = rng.randrange(256)
    telemetry = [msg for _, msg in StreamDecoder().feed(CAPTURE.read_bytes())]
    for _ in range(n_items):
        r = rng.random()
        if r < 0.55:
            msg = rng.choice(telemetry) if rng.random() < 0.5 else _random_message(rng)
            if rng.random() < 0.05:
                seq = (seq + rng.randint(2, 255)) & 0xFF  # frames "lost"
            frame = bytearray(encode_frame(msg, seq, check=False))
            seq = (seq + 1) & 0xFF
            damage = rng.random()
            if damage < 0.08:
                bit = rng.randrange(len(frame) * 8)
                frame[bit // 8] ^= 1 << (bit % 8)
            elif damage < 0.11:
                del frame[rng.randrange(len(frame)):][:rng.randint(1, 8)]
            elif damage < 0.14:
                pos = rng.randrange(len(frame))
                frame[pos:pos] = rng.randbytes(rng.randint(1, 6))
            yield bytes(frame)
        elif r < 0.65:
            yield rng.randbytes(rng.randint(1, 300))
        elif r < 0.70:
            yield bytes([m.MAGIC]) * rng.randint(1, 20)
        elif r < 0.76:
            yield bytes([m.MAGIC, rng.randint(m.MAX_PAYLOAD_SIZE + 1, 255), rng.randrange(256),
                         rng.randrange(256)])
        elif r < 0.82:
            unknown = [i for i in range(256) if i not in m.MESSAGES_BY_ID]
            yield bytes([m.MAGIC, rng.randint(0, m.MAX_PAYLOAD_SIZE), rng.randrange(256),
                         rng.choice(unknown)])
        elif r < 0.88:
            cls = rng.choice(list(m.MESSAGES_BY_ID.values()))
            bad = rng.choice([x for x in range(m.MAX_PAYLOAD_SIZE + 1) if x != cls.PAYLOAD_SIZE])
            yield bytes([m.MAGIC, bad, rng.randrange(256), cls.MSG_ID])
        elif r < 0.94:
            # a header that claims a long frame, followed by real frames it must not swallow
            yield bytes([m.MAGIC, m.Telemetry.PAYLOAD_SIZE, rng.randrange(256),
                         m.Telemetry.MSG_ID])
        else:
            yield bytes(rng.randrange(256) for _ in range(rng.randint(1, 40)))


def _chunks(data: bytes, rng: random.Random) -> Iterator[bytes]:
    pos = 0
    while pos < len(data):
        n = rng.choice((1, 2, 3, 5, 17, 64, 71, 72, 73, 255, 1024, 4096, 20000))
        yield data[pos:pos + n]
        pos += n


def _compare(cdec: c_harness.CDecoder, data: bytes, rng: random.Random
             ) -> dict[str, int]:
    """Feeds `data` in random chunks to both decoders, checking after every chunk."""
    cdec.init()
    py = StreamDecoder()
    whole = StreamDecoder()   # the Python decoder with the whole stream at once
    all_py: list[tuple[int, int, tuple[int, ...]]] = []
    for k, chunk in enumerate(_chunks(data, rng)):
        got_py = _py_frames(py, chunk)
        got_c = cdec.feed(chunk)
        assert got_c == got_py, f"chunk {k}"
        assert cdec.stats() == py.stats.as_dict(), f"chunk {k}"
        all_py += got_py
    assert _py_frames(whole, data) == all_py
    assert whole.stats.as_dict() == py.stats.as_dict()
    return py.stats.as_dict()


def test_differential_seeded_stream_hits_every_counter(cdec: c_harness.CDecoder) -> None:
    rng = random.Random(12)
    data = b"".join(damaged_stream(rng, 30_000))
    stats = _compare(cdec, data, rng)
    for name in STATS_FIELDS:
        assert stats[name] > 0, (name, stats)
    assert stats["frames_ok"] > 10_000


def test_differential_the_demo_capture(cdec: c_harness.CDecoder) -> None:
    data = CAPTURE.read_bytes()
    stats = _compare(cdec, data, random.Random(5))
    assert stats["frames_ok"] > 5000 and stats["garbage_bytes"] == 0


def test_differential_reset_keeps_counters(cdec: c_harness.CDecoder) -> None:
    rng = random.Random(3)
    data = b"".join(damaged_stream(rng, 400))
    cdec.init()
    py = StreamDecoder()
    for k in range(0, len(data), 997):
        assert cdec.feed(data[k:k + 997]) == _py_frames(py, data[k:k + 997])
        if k % 3 == 0:
            cdec.reset()
            py.reset()
        assert cdec.stats() == py.stats.as_dict()


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 60),
       garbage=st.binary(max_size=MAX_FRAME_SIZE * 2))
def test_differential_hypothesis(cdec: c_harness.CDecoder, seed: int, n: int,
                                 garbage: bytes) -> None:
    rng = random.Random(seed)
    items = list(damaged_stream(rng, n))
    items.insert(rng.randrange(len(items) + 1), garbage)
    _compare(cdec, b"".join(items), rng)

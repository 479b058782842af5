#!/usr/bin/env python3
"""Writes the seed corpus of every fuzz target into fuzz/corpus/<target>/ (a few KB each).

Run from anywhere: `python3 fuzz/seeds.py`. The reader seeds include 24 particles cut from
the real dam-break frame 1 (../shared/data/dambreak), when it is there; everything else is
synthetic. Files the fuzzer adds later (crash regressions) live next to these and are kept.
"""
import gzip
import os
import random
import struct

HERE = os.path.dirname(os.path.abspath(__file__))
CORPUS = os.path.join(HERE, "corpus")
DAMBREAK = os.path.join(HERE, "..", "..", "shared", "data", "dambreak")


def put(target, name, data):
    d = os.path.join(CORPUS, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def f32(*v):
    return b"".join(struct.pack("<f", x) for x in v)


def pipeline_seed(rng, n, camera_kind, stages=0xFFFF, raw=False, frames=3, dts=(2, 2, 2)):
    """Bytes for bodies::pipeline: 96x64 px, spacing 2, the dam-break camera (kind 3)."""
    b = bytearray([95, 63, 1])
    if camera_kind == 3:
        b += bytes([3, 80, 6])
    elif camera_kind == 0:
        b += bytes([0]) + f32(0, 1.5, 5, 0, 0.5, 0) + bytes([0]) + f32(0.8, 0.1, 20)
    else:
        b += bytes([1]) + f32(0, 3, 0.1, 0, 0, 0) + f32(-2, 2, -2, 2, 0.1, 10)
    b += bytes([0, 0])  # radius 0.05, no parameter overrides
    b += struct.pack("<H", stages)
    b += bytes([n, 255, 255, 1 if not raw else 0])
    for _ in range(n):
        if raw:
            b += f32(*[rng.uniform(-3, 3) for _ in range(10)])
        else:
            b += bytes(rng.randrange(256) for _ in range(10))
    b += bytes([1, frames - 1]) + bytes(dts)
    return bytes(b)


def project_splat_seed(rng, n):
    cam = f32(0, 1.5, 5, 0, 0.9, 0, 0.8, 20)
    cols = [rng.uniform(-1, 1) for _ in range(7 * n)]
    for k in range(6 * n, 7 * n):
        cols[k] = abs(cols[k])
    return cam + f32(*cols)


def march_seed(rng, nx, ny, raw):
    b = bytearray([nx - 1, ny - 1, 1]) + f32(0.5) + bytes([8, 4, 1 if raw else 0])
    for _ in range(nx * ny):
        if raw:
            b += f32(rng.choice([1.0, 1.2, float("inf"), 1e30, 1e-40])) + f32(rng.uniform(0, 2))
        else:
            b += bytes(rng.randrange(256) for _ in range(5))
    b += bytes([3]) + bytes(rng.randrange(256) for _ in range(nx * ny))
    return bytes(b)


def real_bgeo_cut(n=24):
    """Frame 1's 102-byte header with nPoints = n, its first n records, the trailer."""
    path = os.path.join(DAMBREAK, "bgeo", "ParticleData_Fluid_1.bgeo")
    if not os.path.exists(path):
        return None
    raw = gzip.decompress(open(path, "rb").read())
    head = bytearray(raw[:102])
    head[9:13] = struct.pack(">i", n)
    return bytes(head) + raw[102 : 102 + 36 * n] + b"\x00\xff"


def be(fmt, *v):
    return struct.pack(">" + fmt, *v)


def bgeo(points):
    """Synthetic classic BGEO v5: id (int), v (vector)."""
    n = len(points)
    b = b"BgeoV" + be("9i", 5, n, 0, 0, 0, 2, 0, 0, 0)
    for name, comps, ty in [(b"id", 1, 1), (b"v", 3, 5)]:
        b += be("h", len(name)) + name + be("Hi", comps, ty) + be("i", 0) * comps
    for i, (p, v) in enumerate(points):
        b += be("4f", *p, 1.0) + be("i", i) + be("3f", *v)
    return b + b"\x00\xff"


def vtk(points, binary):
    n = len(points)
    enc = "BINARY" if binary else "ASCII"
    out = f"# vtk DataFile Version 4.1\nseed\n{enc}\nDATASET UNSTRUCTURED_GRID\n".encode()

    def vals(fmt, xs):
        if binary:
            return b"".join(be(fmt, x) for x in xs) + b"\n"
        return " ".join(str(x) for x in xs).encode() + b"\n"

    out += f"POINTS {n} float\n".encode() + vals("f", [c for p, _ in points for c in p])
    out += f"CELLS {n} {2 * n}\n".encode() + vals("I", [c for i in range(n) for c in (1, i)])
    out += f"CELL_TYPES {n}\n".encode() + vals("i", [1] * n)
    out += f"POINT_DATA {n}\nSCALARS id unsigned_int 1\nLOOKUP_TABLE id_table\n".encode()
    out += vals("I", range(n))
    out += f"FIELD FieldData 1\nvelocity 3 {n} float\n".encode()
    out += vals("f", [c for _, v in points for c in v])
    return out


def ply(points, fmt):
    n = len(points)
    head = f"ply\nformat {fmt} 1.0\nelement vertex {n}\n"
    head += "".join(f"property float {p}\n" for p in ["x", "y", "z", "vx", "vy", "vz"])
    head += "property uint id\nend_header\n"
    out = head.encode()
    for i, (p, v) in enumerate(points):
        if fmt == "ascii":
            out += (" ".join(str(x) for x in (*p, *v)) + f" {i}\n").encode()
        else:
            e = "<" if fmt == "binary_little_endian" else ">"
            out += struct.pack(e + "6fI", *p, *v, i)
    return out


def config_seeds():
    yield "minimal.toml", b"[params]\nparticle_radius = 0.02\n"
    yield "small_screen.toml", (
        b"[screen]\nwidth = 64\nheight = 48\nspacing = 2.0\n\n"
        b"[capacities]\nwater = 64\ntriangles = 256\nfoam = 256\n\n"
        b"[run]\ndt = 0.02\n"
    )
    yield "stages_off.toml", (
        b"[stages]\ndensity = false\nangular_momentum = false\n\n"
        b"[screen]\nwidth = 32\nheight = 32\nspacing = 4.0\n"
    )
    yield "look_at.toml", (
        b"[camera.look_at]\neye = [0.0, 10.0, 0.0]\ntarget = [0.0, 0.0, 0.0]\n"
        b"up = [0.0, 0.0, 1.0]\nfov_y_deg = 90.0\nnear = 1e-6\nfar = 1e9\n\n"
        b"[screen]\nwidth = 40\nheight = 30\nspacing = 1.0\n"
    )
    yield "bad_value.toml", b"[params]\nparticle_radius = -1.0\n"


def main():
    rng = random.Random(8)
    put("pipeline", "wave_all_stages", pipeline_seed(rng, 200, 3))
    put("pipeline", "look_at_dt_zero", pipeline_seed(rng, 120, 0, dts=(1, 2, 0)))
    put("pipeline", "ortho_no_sources", pipeline_seed(rng, 64, 1, stages=0xFFFD))
    put("pipeline", "raw_floats", pipeline_seed(rng, 80, 3, raw=True))
    put("pipeline", "empty", bytes([0] * 16))
    for k, n in enumerate([4, 17, 64]):
        put("project_splat", f"random_{n}", project_splat_seed(rng, n))
    put("march", "bytes_12x9", march_seed(rng, 12, 9, False))
    put("march", "bytes_33x3", march_seed(rng, 33, 3, False))
    put("march", "raw_10x10", march_seed(rng, 10, 10, True))
    pts = [((rng.uniform(-1, 1), rng.uniform(0, 1), rng.uniform(-1, 1)),
            (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-2, 2))) for _ in range(12)]
    cut = real_bgeo_cut()
    if cut is not None:
        put("read_bgeo", "dambreak_1_first24", cut)
        put("read_bgeo", "dambreak_1_first24.gz", gzip.compress(cut, mtime=0))
    put("read_bgeo", "synthetic_12", bgeo(pts))
    put("read_bgeo", "empty_0", bgeo([]))
    put("read_vtk", "binary_12", vtk(pts, True))
    put("read_vtk", "ascii_12", vtk(pts, False))
    put("read_vtk", "ascii_12.gz", gzip.compress(vtk(pts, False), mtime=0))
    for fmt in ["ascii", "binary_little_endian", "binary_big_endian"]:
        put("read_ply", f"{fmt}_12", ply(pts, fmt))
    for name, data in config_seeds():
        put("config", name, data)


if __name__ == "__main__":
    main()

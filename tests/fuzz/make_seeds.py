#!/usr/bin/env python3
"""Writes the fuzz targets' seed corpora (tests/fuzz/corpus/<target>/): small valid inputs of
every form each parser accepts, and a few it must refuse. The .tsb seeds come from `tessera
convert` (pass the build's tessera binary); everything else is written here. The corpora are
kept in the repository; rerun this only to change them."""

import gzip
import os
import shutil
import struct
import subprocess
import sys
import tempfile

root = os.path.dirname(os.path.abspath(__file__))
repo = os.path.dirname(os.path.dirname(root))
corpus = os.path.join(root, "corpus")


def put(target, name, data):
    d = os.path.join(corpus, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)


def voxels(n, fmt="B"):
    return b"".join(struct.pack("<" + fmt, (i * 7) % 251) for i in range(n))


# --- config: the shipped configs, the test configs, and --set overrides after "#--set".
for d in ("configs", "tests/cli/configs"):
    for f in sorted(os.listdir(os.path.join(repo, d))):
        if f.endswith(".toml"):
            with open(os.path.join(repo, d, f)) as src:
                put("config", d.replace("/", "_") + "_" + f, src.read())
put("config", "procedural_orbit_sets.toml",
    '[volume]\nprocedural = { dims = [32, 32, 32], type = "float32" }\n'
    '[transfer_function]\npoints = [[0.0, 0, 0, 0, 0], [1.0, 1, 0.5, 0, 0.8]]\n'
    '[camera]\nposition = [80, 60, 40]\nlook_at = [16, 16, 16]\nup = [0, 0, 1]\n'
    '[camera.orbit]\nframes = 12\nelevation_deg = 30\naxis = [0, 0, 1]\n'
    '[image]\nwidth = 64\nheight = 48\n'
    '#--set\ndecomposition.block_size=[8,16,32]\ndecomposition.tile_size=[16,16]\n'
    'render.step=0.25\nshading.enabled=true\nshading.light_direction=[1,0,0]\n')
put("config", "raw_keys.toml",
    '[volume]\npath = "v_9x9x9_uint16.raw"\ntype = "uint16"\ndims = [9, 9, 9]\n'
    'spacing = [1.0, 2.0, 0.5]\nheader_bytes = 0\nendian = "big"\nmode = "offline"\n'
    '[transfer_function]\ncolor = [[0, 1, 1, 1], [1000, 1, 0, 0]]\n'
    'opacity = [[0, 0], [1000, 1]]\nunit_distance = 2.0\n'
    '[composite]\nscheme = "bsp-binary-swap"\ntile_transfer = "two-sided"\n'
    '[optimize]\nempty_blocks = false\nsimd = false\n[runtime]\nthreads = 2\nio_threads = 1\n'
    'max_block_memory = 1048576\n')

# --- transfer_function: the brain's, and the other forms.
with open(os.path.join(repo, "configs", "tf_brain.json")) as src:
    put("transfer_function", "tf_brain.json", src.read())
put("transfer_function", "points.json",
    '{"points": [[0, 0, 0, 0, 0], [0.5, 1, 0, 0, 0.5], [1, 1, 1, 1, 1]]}')
put("transfer_function", "color_opacity.json",
    '{"color": [[-1e3, 0, 0, 1], [1e3, 1, 1, 0]], "opacity": [[-1e3, 0], [0, 0.2], [1e3, 1]],'
    ' "unit_distance": 0.5}')
put("transfer_function", "extreme.json", '{"points": [[-1e300, 0, 0, 0, 0], [1e300, 1, 1, 1, 1]]}')

# --- raw_name
for n in ("ch2better_301x370x316_uint8.raw", "v_9x9x9_uint16.raw", "dir/a_b_1x2x3_float32.raw",
          "v_99999999999999999999x2x2_uint8.raw", "x_0x1x1_uint8.raw", "v_4x4x4_int16.raw"):
    put("raw_name", n.replace("/", "_"), n)

# --- nrrd: attached raw, gzip, big-endian, float with spacings, detached naming data.raw.
def nrrd(fields, data=b""):
    return ("NRRD0004\n" + "".join(f"{k}: {v}\n" for k, v in fields) + "\n").encode() + data

put("nrrd", "uint8_raw.nrrd", nrrd([("type", "uint8"), ("dimension", 3), ("sizes", "6 5 4"),
                                    ("encoding", "raw")], voxels(120)))
put("nrrd", "int16_big.nrrd", nrrd([("type", "short"), ("dimension", 3), ("sizes", "4 4 4"),
                                    ("endian", "big"), ("encoding", "raw"),
                                    ("spacings", "1 2 0.5")],
                                   b"".join(struct.pack(">h", i - 30) for i in range(64))))
put("nrrd", "float_gzip.nrrd", nrrd([("type", "float"), ("dimension", 3), ("sizes", "5 5 5"),
                                     ("encoding", "gzip"), ("space directions",
                                                            "(1,0,0) (0,1.5,0) (0,0,2)")],
                                    gzip.compress(voxels(125, "f"), mtime=0)))
put("nrrd", "four_axes.nrrd", nrrd([("type", "uint16"), ("dimension", 4), ("sizes", "1 3 3 3"),
                                    ("encoding", "raw")], voxels(27, "H")))
put("nrrd", "detached.nhdr", nrrd([("type", "uint8"), ("dimension", 3), ("sizes", "16 16 16"),
                                   ("encoding", "raw"), ("byte skip", 4096),
                                   ("data file", "data.raw")]))
put("nrrd", "detached_line_skip.nhdr", nrrd([("type", "double"), ("dimension", 3),
                                             ("sizes", "4 4 4"), ("encoding", "raw"),
                                             ("line skip", 1), ("datafile", "./data.raw")]))

# --- nifti: NIfTI-1 (348-byte header + 4 bytes extension flag) and NIfTI-2 (540 + 4).
def nifti1(dims, datatype, bitpix, data, pixdim=(1, 1, 1), slope=0.0, inter=0.0, magic=b"n+1\0",
           ext=b""):
    h = bytearray(348)
    struct.pack_into("<i", h, 0, 348)
    struct.pack_into("<8h", h, 40, len(dims), *dims, *([1] * (7 - len(dims))))
    struct.pack_into("<hh", h, 70, datatype, bitpix)
    struct.pack_into("<8f", h, 76, 1.0, *pixdim, 1, 1, 1, 1)
    struct.pack_into("<f", h, 108, 352.0 + len(ext))  # vox_offset
    struct.pack_into("<ff", h, 112, slope, inter)
    h[344:348] = magic
    return bytes(h) + (b"\1\0\0\0" if ext else b"\0\0\0\0") + ext + data

def nifti2(dims, datatype, bitpix, data):
    h = bytearray(540)
    struct.pack_into("<i", h, 0, 540)
    h[4:12] = b"n+2\0\r\n\x1a\n"
    struct.pack_into("<hh", h, 12, datatype, bitpix)
    struct.pack_into("<8q", h, 16, len(dims), *dims, *([1] * (7 - len(dims))))
    struct.pack_into("<8d", h, 104, 1.0, 1, 1, 1, 1, 1, 1, 1)
    struct.pack_into("<q", h, 168, 544)  # vox_offset
    struct.pack_into("<dd", h, 176, 0.0, 0.0)
    return bytes(h) + b"\0\0\0\0" + data

put("nifti", "uint8.nii", nifti1((5, 4, 3), 2, 8, voxels(60)))
put("nifti", "int16_scaled.nii", nifti1((4, 4, 4), 4, 16, voxels(64, "h"), (1, 2, 3), 2.0, -5.0))
put("nifti", "float32.nii", nifti1((3, 3, 3, 1), 16, 32, voxels(27, "f"), (0.5, 0.5, 1)))
put("nifti", "nifti2_uint16.nii", nifti2((4, 3, 2), 512, 16, voxels(24, "H")))
put("nifti", "with_extension.nii", nifti1((5, 4, 3), 2, 8, voxels(60),
                                        ext=struct.pack("<ii", 32, 6) + b"comment text, 24 bytes.."))
put("nifti", "uint8.nii.gz", gzip.compress(nifti1((5, 4, 3), 2, 8, voxels(60)), mtime=0))
put("nifti", "overflowing_scale.nii", nifti1((2, 2, 2), 16, 32, voxels(8, "f"), slope=3e38))

# --- bricked: tessera convert of small raw volumes (uint8, uint16, float32; odd block sizes).
if len(sys.argv) > 1:
    tessera = sys.argv[1]
    with tempfile.TemporaryDirectory() as tmp:
        for name, fmt, dims, bs in (("v_10x9x8_uint8.raw", "B", (10, 9, 8), "8,8,8"),
                                     ("v_7x7x7_uint16.raw", "H", (7, 7, 7), "4,5,7"),
                                     ("v_12x5x3_float32.raw", "f", (12, 5, 3), "16,16,16")):
            raw = os.path.join(tmp, name)
            with open(raw, "wb") as f:
                f.write(voxels(dims[0] * dims[1] * dims[2], fmt))
            out = os.path.join(tmp, name.replace(".raw", ".tsb"))
            subprocess.run([tessera, "convert", raw, out, "--block-size", bs], check=True,
                           stdout=subprocess.DEVNULL)
            os.makedirs(os.path.join(corpus, "bricked"), exist_ok=True)
            shutil.copy(out, os.path.join(corpus, "bricked"))

# --- message: the header (magic, kind, frame, tile, a, b, source rank, rect) and pixels.
def message(kind, frame, tile, a, b, rect, pixels=True):
    w, h = rect[2] - rect[0], rect[3] - rect[1]
    head = struct.pack("<II9i", 0x54455353, kind, frame, tile, a, b, 0, *rect)
    return head + (struct.pack(f"<{w * h * 4}f", *[0.25] * (w * h * 4)) if pixels else b"")

put("message", "continue.bin", message(1, 3, 7, 2, 0, (0, 0, 4, 2)))
put("message", "tile.bin", message(2, 0, 1, 0, 0, (8, 8, 10, 11)))
put("message", "tile_placed.bin", message(3, 1, 0, 0, 0, (0, 0, 16, 16), pixels=False))
put("message", "cancel.bin", message(4, 2, 5, 1, 4, (0, 0, 0, 0), pixels=False))
put("message", "block_image.bin", message(5, 0, 0, 6, 0, (2, 3, 5, 4)))
put("message", "swap_piece.bin", message(6, 0, 2, 3, 1, (0, 0, 3, 3)))

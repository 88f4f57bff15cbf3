#!/usr/bin/env python3
"""Writes fuzz/corpus/<target>/: the hostile inputs that once panicked, aborted, hung or
were trusted, as small files (standard library only). `tests/suite/fuzz_corpus.rs` replays them
on the stable toolchain; cargo-fuzz starts from them.  Run from the repository root:

    python3 fuzz/make_corpus.py
"""
import json
import struct
import zlib
from pathlib import Path

ROOT = Path(__file__).resolve().parent / "corpus"


def put(target: str, name: str, data: bytes) -> None:
    d = ROOT / target
    d.mkdir(parents=True, exist_ok=True)
    (d / name).write_bytes(data)


def npy(header: str, data: bytes = b"") -> bytes:
    h = header.encode()
    while (10 + len(h) + 1) % 64:
        h += b" "
    h += b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(h)) + h + data


def shared_strip_tiff(w: int, h: int, pages: int) -> bytes:
    strip = w * h
    first = 8 + strip
    out = b"II*\x00" + struct.pack("<I", first) + b"\x07" * strip
    n = 8
    ifd_len = 2 + 12 * n + 4
    for k in range(pages):
        nxt = 0 if k + 1 == pages else first + (k + 1) * ifd_len
        tags = [(256, 4, w), (257, 4, h), (258, 3, 8), (259, 3, 1), (262, 3, 1), (273, 4, 8), (278, 4, h), (279, 4, w * h)]
        out += struct.pack("<H", n)
        for tag, ty, val in tags:
            out += struct.pack("<HHI", tag, ty, 1) + (struct.pack("<HH", val, 0) if ty == 3 else struct.pack("<I", val))
        out += struct.pack("<I", nxt)
    return out


def png_header(w: int, h: int, depth: int, color: int) -> bytes:
    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, color, 0, 0, 0))
            + chunk(b"IDAT", b"\x78\x9c\x63\x00\x00") + chunk(b"IEND", b""))


def labelme(size: int, shapes: list) -> bytes:
    return json.dumps({"imageWidth": size, "imageHeight": size, "shapes": shapes}).encode()


def main() -> None:
    # NPY: claims 10^12 elements; a shape product that overflows; truncated data.
    put("npy", "huge_shape.npy", npy("{'descr': '<f4', 'fortran_order': False, 'shape': (1000000, 1000000), }", b"\0" * 16))
    put("npy", "overflow_shape.npy", npy("{'descr': '<f4', 'fortran_order': False, 'shape': "
                                          "(18446744073709551615, 18446744073709551615), }"))
    put("npy", "truncated.npy", npy("{'descr': '<u2', 'fortran_order': False, 'shape': (64, 64), }", b"\1" * 30))
    # Found by the npy fuzz target: no element, but an axis product beyond isize.
    put("npy", "empty_axis_overflow.npy", npy("{'descr': '<f4', 'fortran_order': False, 'shape': "
                                               "(0, 18446744073709551615), }"))
    put("npy", "header_too_long.npy", b"\x93NUMPY\x02\x00" + struct.pack("<I", 1 << 30) + b"{")
    # TIFF: pages sharing one strip (a small file claiming a huge stack); a page claiming
    # 60000^2 pixels.
    put("tiff", "shared_strip.tif", shared_strip_tiff(256, 256, 1000))
    put("tiff", "cut_directory.tif", shared_strip_tiff(16, 16, 1)[:8 + 256 + 20])
    big = bytearray(shared_strip_tiff(16, 16, 1))
    # ImageWidth / ImageLength values of the first IFD -> 60000.
    first = 8 + 256
    for entry in (0, 1):
        at = first + 2 + 12 * entry + 8
        big[at:at + 4] = struct.pack("<I", 60000)
    put("tiff", "huge_page.tif", bytes(big))
    # PNG: 65535^2 RGBA16 in 60 bytes; a valid header of 30000^2 grey.
    put("png", "rgba16_65535.png", png_header(65535, 65535, 16, 6))
    put("png", "grey_30000.png", png_header(30000, 30000, 8, 0))
    # Raw: shape 65535 x 65535 f32 stated for a tiny file.
    put("raw", "absurd_shape.bin", struct.pack("<HHBBBB", 65535, 65535, 2, 0, 0, 0) + b"\0" * 32)
    # LabelMe: too many shapes; a zig-zag polygon whose every edge spans the image.
    tri = {"label": "lumen", "points": [[10, 10], [20, 10], [15, 20]], "shape_type": "polygon"}
    put("labelme", "many_shapes.json", labelme(64, [tri] * 300))
    zig = [[round(255 * k / 4000, 3), 0 if k % 2 == 0 else 255] for k in range(4000)]
    put("labelme", "zigzag.json", labelme(256, [{"label": "lumen", "points": zig, "shape_type": "polygon"}]))
    put("labelme", "nan_point.json", b'{"imageWidth": 64, "imageHeight": 64, "shapes": [{"label": "a", '
                                      b'"points": [[1, 1], [NaN, 2], [3, 3]]}]}')
    put("labelme", "huge_image.json", labelme(1 << 20, [tri]))
    # Model configs: absurd sizes.
    cfg = {"objects": ["sheath", "tissue"], "alines": 64, "depth": 128, "branches": 3, "seam_pad": 8,
           "backbone_width": 8, "n0": 8, "nx": 8, "backbone": True, "presence": True, "auxiliary": True}
    for name, patch in [("alines_1e9", {"alines": 1_000_000_000}), ("depth_2e21", {"depth": 1 << 21}),
                        ("pixels_4096sq", {"alines": 4096, "depth": 4096})]:
        put("model_config", f"{name}.json", json.dumps({**cfg, **patch}).encode())
    # Weights folders: a NaN tensor; an index claiming 10^12 values; a name escaping the folder.
    nan = npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }", struct.pack("<ff", 1.0, float("nan")))
    idx = lambda tensors: json.dumps({"format": "oct-acenet weights 1", "tensors": tensors}).encode()
    put("weights_dir", "nan_tensor", idx([{"name": "fuse.weight", "shape": [2]}]) + b"\0" + nan)
    put("weights_dir", "huge_index", idx([{"name": "fuse.weight", "shape": [1000000, 1000000]}]) + b"\0")
    put("weights_dir", "escaping_name", idx([{"name": "../../etc/passwd", "shape": [2]}]) + b"\0")
    ok = npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }", struct.pack("<ff", 3.0, 4.0))
    # Federated: an honest-looking update claiming 0xff << 56 samples; a wrong shape.
    count = lambda n: struct.pack("<Q", n)
    good = idx([{"name": "fuse.weight", "shape": [2]}]) + b"\0" + ok
    put("fed_update", "u64_samples", count(2**64 - 1) + good)
    put("fed_update", "zero_samples", count(0) + good)
    put("fed_update", "wrong_shape", count(10) + idx([{"name": "fuse.weight", "shape": [3]}]) + b"\0" + ok)
    put("fed_update", "valid", count(10) + good)
    # DICOM: the two smallest test files, and the IVOCT For Processing one cut inside its
    # pixel data (the in-place frame reader must refuse the missing frames).
    dcm = ROOT.parent.parent / "oct-core" / "tests" / "data" / "dicom"
    for name in ("us_palette.dcm", "us_rgb_planar.dcm"):
        put("dicom", name, (dcm / name).read_bytes())
    put("dicom", "ivoct_cut.dcm", (dcm / "ivoct_processing.dcm").read_bytes()[:6000])
    # Found by the `dicom` target (2026-12-24): files of a few KB whose element headers
    # claim 800-900 MB, which dicom-rs allocated before reading (0.8-1 s and 0.8-0.9 GB
    # each, a 30 s timeout under ASan), and unknown_vr_read_as_un.dcm, whose VR bytes "HN"
    # dicom-rs reads as UN with a 4-byte length (1.85 GB), and meta_length_covers_pixels.dcm,
    # whose meta group length runs past the pixel data, where dicom-rs then reads a 3 GB
    # length, and ul_of_two_bytes.dcm, after whose 2-byte UL dicom-rs reads every header out
    # of line (3.3 GB), and group_fffe_element.dcm, a (FFFE,FFFF) tag that dicom-rs reads as a
    # 4.26 GB UN element. Kept as the fuzzer wrote them.
    # Stabiliser: header (A-lines, depth, window, patch, loop check, flags + frames), pixels.
    put("stabilizer", "smallest", bytes([0, 0, 0, 0, 0, 0]) + bytes(range(64)))
    put("stabilizer", "window_one_nan", bytes([40, 20, 0, 2, 1, 0x33]) + bytes([7, 255, 9] * 300))
    put("stabilizer", "constant", bytes([56, 31, 63, 4, 3, 0x13]) + bytes([128] * 2000))
    total = sum(p.stat().st_size for p in ROOT.rglob("*") if p.is_file())
    print(f"wrote {sum(1 for p in ROOT.rglob('*') if p.is_file())} files, {total} bytes, under {ROOT}")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Feeds the example programs hostile files and options, each under an 8 GiB address-space
limit and a 30 s timeout, and counts the outcomes: accepted, refused with a clear error,
flagged (denurd's exit 3), panic, abort, hang, damaged file, unclear message.

    python3 fuzz/make_corpus.py
    cargo build --profile test --examples      # or --release, with --bin-dir target/release/examples
    python3 fuzz/sweep.py --bin-dir target/debug/examples

A refusal is "clear" when it exits 1 or 2 and its message names what is wrong in words: no
Rust Debug output (`Name { field: .. }`), no panic text, and a path or `--option` named.
Exit status 1 unless every case is accepted, refused clearly or flagged.
"""
import argparse
import json
import os
import resource
import shutil
import struct
import subprocess
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CORPUS = ROOT / "fuzz" / "corpus"


def limit():
    resource.setrlimit(resource.RLIMIT_AS, (8 << 30, 8 << 30))


def npy(shape, data: bytes, descr="<f4") -> bytes:
    h = f"{{'descr': '{descr}', 'fortran_order': False, 'shape': {tuple(shape)}, }}".encode()
    while (10 + len(h) + 1) % 64:
        h += b" "
    h += b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(h)) + h + data


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin-dir", default=str(ROOT / "target" / "release" / "examples"))
    ap.add_argument("--timeout", type=float, default=30.0)
    ap.add_argument("--json", help="write every case's outcome here")
    a = ap.parse_args()
    b = Path(a.bin_dir)
    tmp = Path(tempfile.mkdtemp(prefix="oct-sweep-"))
    cases = []  # (name, argv, precious files that must survive)

    def case(name, argv, precious=()):
        cases.append((name, [str(x) for x in argv], list(precious)))

    # Stream inputs: every corpus file through each program that reads streams.
    streams = [p for t in ("npy", "tiff") for p in sorted((CORPUS / t).iterdir())]
    extra = {
        "depth1.npy": npy((6, 256, 1), struct.pack("<1536f", *[float(k % 7) for k in range(1536)])),
        "one_aline.npy": npy((3, 1, 256), b"\0" * 3 * 256 * 4),
        "finite_huge.npy": npy((2, 64, 32), struct.pack("<4096f", *([3.4e38] + [0.0] * 4095))),
        "nan.npy": npy((2, 64, 32), struct.pack("<4096f", *([float("nan")] + [0.0] * 4095))),
        "four_dims.npy": npy((1, 2, 3, 4), b"\0" * 96),
        "empty.npy": b"",
    }
    for name, data in extra.items():
        (tmp / name).write_bytes(data)
        streams.append(tmp / name)
    zero = tmp / "zero.npy"
    zero.symlink_to("/dev/zero")
    streams += [zero, tmp]
    for s in streams:
        out = tmp / f"out-{s.name}"
        case(f"denurd {s.name}", [b / "denurd", "--input", s, "--output", out / "c.npy"])
        case(f"scan-view {s.name}", [b / "scan-view", "--input", s, "--out", out / "view"])
        case(f"acenet {s.name}", [b / "acenet", "--input", s, "--model", "classical", "--out", out / "s.npy"])
    for p in sorted((CORPUS / "png").iterdir()):
        d = tmp / f"pngdir-{p.stem}"
        d.mkdir()
        shutil.copy(p, d / "frame.png")
        case(f"acenet png {p.name}", [b / "acenet", "--input", d, "--model", "classical", "--out", tmp / f"{p.stem}.npy"])
    # Model folders with hostile configs.
    for p in sorted((CORPUS / "model_config").iterdir()):
        d = tmp / f"model-{p.stem}"
        d.mkdir()
        shutil.copy(p, d / "config.json")
        (d / "model.bpk").write_bytes(b"x")
        case(f"acenet --model {p.name}", [b / "acenet", "--model", d, "--out", tmp / f"m-{p.stem}.npy"])
    # Annotated training folders: hostile LabelMe files beside a valid picture, and a
    # hostile picture beside a valid annotation.
    def grey_png(size: int) -> bytes:
        import zlib as z
        raw = b"".join(b"\0" + bytes([40]) * size for _ in range(size))
        def chunk(kind, body):
            return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", z.crc32(kind + body))
        return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", size, size, 8, 0, 0, 0, 0))
                + chunk(b"IDAT", z.compress(raw)) + chunk(b"IEND", b""))
    for p in sorted((CORPUS / "labelme").iterdir()):
        d = tmp / f"ann-{p.stem}"
        d.mkdir()
        # The OCT task's labels, so the polygons are filled, not refused by name.
        (d / "a.json").write_bytes(p.read_bytes().replace(b'"lumen"', b'"mucosa"'))
        try:
            size = json.loads(p.read_text()).get("imageWidth", 64)
        except ValueError:
            size = 64
        (d / "a.png").write_bytes(grey_png(min(int(size), 512)))
        shutil.copy(d / "a.json", d / "b.json")
        shutil.copy(d / "a.png", d / "b.png")
        case(f"train-acenet --data {p.name}", [b / "train-acenet", "--task", "oct", "--data", d, "--minutes", "0.02",
                                               "--out", tmp / f"train-{p.stem}"])
    d = tmp / "ann-devzero"
    d.mkdir()
    (d / "a.json").symlink_to("/dev/zero")
    (d / "a.png").write_bytes(grey_png(64))
    case("train-acenet --data json->/dev/zero", [b / "train-acenet", "--task", "oct", "--data", d, "--minutes", "0.02",
                                                  "--out", tmp / "train-devzero"])
    for p in sorted((CORPUS / "png").iterdir()):
        d = tmp / f"annpng-{p.stem}"
        d.mkdir()
        (d / "a.json").write_text(json.dumps({"imageWidth": 64, "imageHeight": 64, "shapes": []}))
        shutil.copy(p, d / "a.png")
        case(f"train-acenet --data {p.name}", [b / "train-acenet", "--task", "oct", "--data", d, "--minutes", "0.02",
                                               "--out", tmp / f"trainpng-{p.stem}"])
    # Counts and options.
    for n in ("1000000000", "18446744073709551615"):
        case(f"synth --frames {n}", [b / "synth", "--frames", n, "--out", tmp / f"synth-{n}.npy"])
        case(f"scan-sim --frames {n}", [b / "scan-sim", "--frames", n])
    sample = ROOT / "examples" / "data" / "sample_oct.npy"
    for opt in (["--band=-5:10"], ["--band", "10:5"], ["--report-frame", "99999"], ["--truth", tmp / "missing.npy"],
                ["--window", "100000"], ["--reference", "99999"]):
        case(f"denurd {' '.join(map(str, opt))}", [b / "denurd", "--input", sample, "--output", tmp / "d.npy", *opt])
    case("scan-sim --csv into a missing folder", [b / "scan-sim", "--csv", tmp / "no" / "x.csv"])
    # Federated: hostile folders from the weights corpus, aggregated with an honest one.
    g = tmp / "global"
    g.mkdir()
    idx = {"format": "oct-acenet weights 1", "tensors": [{"name": "fuse.weight", "shape": [2]}]}
    (g / "index.json").write_text(json.dumps(idx))
    (g / "fuse.weight.npy").write_bytes(npy((2,), struct.pack("<ff", 0.0, 0.0)))
    honest = tmp / "honest"
    shutil.copytree(g, honest)
    (honest / "fuse.weight.npy").write_bytes(npy((2,), struct.pack("<ff", 1.0, 2.0)))
    for p in sorted((CORPUS / "weights_dir").iterdir()):
        d = tmp / f"w-{p.name}"
        d.mkdir()
        data = p.read_bytes()
        i = data.index(0) if 0 in data else len(data)
        (d / "index.json").write_bytes(data[:i])
        (d / "fuse.weight.npy").write_bytes(data[i + 1:])
        case(f"fed-client aggregate {p.name} first",
             [b / "fed-client", "aggregate", "--global", g, "--update", f"{d}:10", "--update", f"{honest}:10",
              "--out", tmp / f"agg-{p.name}"])
        case(f"fed-client compare {p.name}", [b / "fed-client", "compare", honest, d, "--tolerance", "1e9"])
    case("fed-client aggregate u64::MAX", [b / "fed-client", "aggregate", "--global", g, "--update",
                                           f"{honest}:18446744073709551615", "--out", tmp / "agg-max"])
    case("fed-client compare --tolerance nan", [b / "fed-client", "compare", g, honest, "--tolerance", "nan"])
    precious = tmp / "metrics.json"
    precious.write_text("precious")
    case("fed-client evaluate --out existing", [b / "fed-client", "evaluate", "--site-dir", tmp / "site", "--received",
                                                 g, "--part", "all", "--out", precious], [precious])
    case("fed-client train --local-epochs 0", [b / "fed-client", "train", "--site-dir", tmp / "site", "--task", "oct",
                                                "--received", g, "--part", "all", "--out", tmp / "u", "--local-epochs", "0"])
    case("fed-client train --train-size 1e9", [b / "fed-client", "train", "--site-dir", tmp / "site", "--task", "oct",
                                                "--received", g, "--part", "all", "--out", tmp / "u2", "--train-size",
                                                "1000000000"])

    counts = {}
    results = []
    for name, argv, keep in cases:
        before = {p: p.read_bytes() for p in map(Path, keep)}
        try:
            r = subprocess.run(argv, capture_output=True, timeout=a.timeout, preexec_fn=limit, cwd=ROOT)
            text = (r.stderr + r.stdout).decode(errors="replace")
            if r.returncode < 0:
                outcome = "abort"
            elif r.returncode == 101 or "panicked" in text:
                outcome = "panic"
            elif r.returncode == 0:
                outcome = "accepted"
            elif r.returncode == 3:
                outcome = "flagged"
            elif r.returncode in (1, 2):
                unclear = " { " in text or ("/" not in text and "--" not in text and ".npy" not in text)
                outcome = "unclear" if unclear else "refused"
            else:
                outcome = f"exit {r.returncode}"
        except subprocess.TimeoutExpired:
            outcome, text = "hang", ""
        if any(p.read_bytes() != v for p, v in before.items()):
            outcome = "damaged"
        counts[outcome] = counts.get(outcome, 0) + 1
        err = r.stderr.decode(errors="replace") if outcome not in ("hang",) else ""
        lines = [x for x in (err or text).strip().splitlines() if x.strip()]
        last = lines[-1:]
        results.append({"case": name, "outcome": outcome, "message": last[0][:300] if last else ""})
        print(f"{outcome:9} {name}: {results[-1]['message'][:160]}")
    print(f"\n{len(cases)} cases: " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())))
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))
    shutil.rmtree(tmp, ignore_errors=True)
    bad = sum(v for k, v in counts.items() if k not in ("accepted", "refused", "flagged"))
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())

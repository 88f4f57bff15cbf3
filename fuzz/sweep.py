#!/usr/bin/env python3
"""Feeds the example programs hostile files and options, each under an 8 GiB address-space
limit and a 30 s timeout, and counts the outcomes: accepted, refused with a clear error,
flagged (denurd's exit 3), panic, abort, hang, damaged file, unclear message.

    python3 fuzz/make_corpus.py
    cargo build --release --workspace --bins --examples
    python3 fuzz/sweep.py --bin-dir target/release/examples   # the command lines beside it

The command lines (oct-denurd, oct-segment, oct-synth, fed-client) are taken from the
folder above `--bin-dir`. A case marked "must refuse" that exits 0 counts as "silent
wrong"; a case with a check counts as "silent wrong" when its check fails.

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

    bins = b.parent if b.name == "examples" else b
    sample0 = ROOT / "examples" / "data" / "sample_oct.npy"

    def case(name, argv, precious=(), must_refuse=False, check=None):
        cases.append((name, [str(x) for x in argv], list(precious), must_refuse, check))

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
        case(f"oct-denurd {s.name}", [bins / "oct-denurd", "--input", s, "--output", out / "c.npy"])
        case(f"scan-view {s.name}", [b / "scan-view", "--input", s, "--out", out / "view"])
        case(f"oct-segment {s.name}", [bins / "oct-segment", "--input", s, "--model", "classical", "--out", out / "s.npy"])
    for p in sorted((CORPUS / "png").iterdir()):
        d = tmp / f"pngdir-{p.stem}"
        d.mkdir()
        shutil.copy(p, d / "frame.png")
        case(f"oct-segment png {p.name}", [bins / "oct-segment", "--input", d / "frame.png", "--model", "classical",
                                           "--out", tmp / f"{p.stem}.npy"])
    # Model folders with hostile configs.
    for p in sorted((CORPUS / "model_config").iterdir()):
        d = tmp / f"model-{p.stem}"
        d.mkdir()
        shutil.copy(p, d / "config.json")
        (d / "model.bpk").write_bytes(b"x")
        case(f"oct-segment --model {p.name}", [bins / "oct-segment", "--input", sample0, "--model", d,
                                               "--out", tmp / f"m-{p.stem}.npy"], must_refuse=True)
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
        case(f"oct-synth --frames {n}", [bins / "oct-synth", "--frames", n, "--out", tmp / f"synth-{n}.npy"],
             must_refuse=True)
        case(f"scan-sim --frames {n}", [b / "scan-sim", "--frames", n])
    sample = ROOT / "examples" / "data" / "sample_oct.npy"
    for opt in (["--band=-5:10"], ["--band", "10:5"], ["--report-frame", "99999"], ["--truth", tmp / "missing.npy"],
                ["--window", "100000"], ["--reference", "99999"]):
        case(f"oct-denurd {' '.join(map(str, opt))}", [bins / "oct-denurd", "--input", sample, "--output",
                                                        tmp / f"d{len(cases)}.npy", *opt], must_refuse=True)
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
             [bins / "fed-client", "aggregate", "--global", g, "--update", f"{d}:10", "--update", f"{honest}:10",
              "--out", tmp / f"agg-{p.name}"])
        case(f"fed-client compare {p.name}", [bins / "fed-client", "compare", honest, d, "--tolerance", "1e9"])
    case("fed-client aggregate u64::MAX", [bins / "fed-client", "aggregate", "--global", g, "--update",
                                           f"{honest}:18446744073709551615", "--out", tmp / "agg-max"])
    case("fed-client compare --tolerance nan", [bins / "fed-client", "compare", g, honest, "--tolerance", "nan"])
    precious = tmp / "metrics.json"
    precious.write_text("precious")
    case("fed-client evaluate --out existing", [bins / "fed-client", "evaluate", "--site-dir", tmp / "site", "--received",
                                                 g, "--part", "all", "--out", precious], [precious])
    case("fed-client train --local-epochs 0", [bins / "fed-client", "train", "--site-dir", tmp / "site", "--task", "oct",
                                                "--received", g, "--part", "all", "--out", tmp / "u", "--local-epochs", "0"])
    case("fed-client train --train-size 1e9", [bins / "fed-client", "train", "--site-dir", tmp / "site", "--task", "oct",
                                                "--received", g, "--part", "all", "--out", tmp / "u2", "--train-size",
                                                "1000000000"])

    # Issue 47's cases, each as the class it stands for.
    # A TIFF whose one strip claims 1000 bytes while its 832 x 256 u8 page needs 212 992.
    def short_strip_tiff(w, h, claimed):
        data = bytes((i * 7) % 251 for i in range(w * h))
        ifd = 8 + len(data)
        entries = [(256, 4, 1, w), (257, 4, 1, h), (258, 3, 1, 8), (259, 3, 1, 1), (262, 3, 1, 1),
                   (273, 4, 1, 8), (277, 3, 1, 1), (278, 4, 1, h), (279, 4, 1, claimed)]
        body = struct.pack("<H", len(entries)) + b"".join(struct.pack("<HHII", *e) for e in entries) + b"\0" * 4
        return b"II*\0" + struct.pack("<I", ifd) + data + body
    (tmp / "short_strip.tif").write_bytes(short_strip_tiff(256, 832, 1000))
    for prog in ("oct-denurd", "oct-segment"):
        flag = "--output" if prog == "oct-denurd" else "--out"
        extra = [] if prog == "oct-denurd" else ["--model", "classical"]
        case(f"{prog} short-strip TIFF", [bins / prog, "--input", tmp / "short_strip.tif", *extra,
                                          flag, tmp / f"{prog}-ss.npy"], must_refuse=True)
    case("scan-view short-strip TIFF", [b / "scan-view", "--input", tmp / "short_strip.tif", "--out", tmp / "ssv"],
         must_refuse=True)
    for v in ("1e308", "120", "nan"):
        case(f"kinematics-demo --beta-a-deg {v}", [b / "kinematics-demo", "--beta-a-deg", v,
                                                   "--figure", tmp / f"k{v}.png"], must_refuse=True)
    case("scan-sim --tissue-speed 1e9", [b / "scan-sim", "--tissue-speed", "1e9", "--frames", "50"], must_refuse=True)
    for v in ("0", "-1", "nan", "inf"):
        case(f"scan-sim --rate {v}", [b / "scan-sim", f"--rate={v}", "--frames", "50"], must_refuse=True,
             check=lambda t: "--rate" in t)
    case("oct-synth --out 8.xyz", [bins / "oct-synth", "--frames", "2", "--alines", "64", "--depth", "32",
                                   "--out", tmp / "8.xyz"], must_refuse=True)
    case("scan-view --size 16384", [b / "scan-view", "--size", "16384", "--out", tmp / "big"], must_refuse=True)
    # A one-frame stream's report names exactly the pictures it wrote.
    one = tmp / "one_frame.npy"
    one.write_bytes(npy((1, 64, 32), struct.pack("<2048f", *[float(k % 13) / 13 for k in range(2048)])))
    rep = tmp / "one-report"

    def report_names_what_it_wrote(text):
        line = next((x for x in text.splitlines() if x.startswith("report")), "")
        named = sorted(n.strip() for n in line.split("(", 1)[-1].rstrip(")").split(","))
        return rep.is_dir() and named == sorted(p.name for p in rep.iterdir())
    case("oct-denurd --report on one frame", [bins / "oct-denurd", "--input", one, "--report", rep],
         check=report_names_what_it_wrote)
    # A poisoned update alone: nothing valid to average.
    poisoned = tmp / "poisoned"
    shutil.copytree(g, poisoned)
    (poisoned / "fuse.weight.npy").write_bytes(npy((2,), struct.pack("<ff", 3e38, 3e38)))
    case("fed-client aggregate 3e38 alone", [bins / "fed-client", "aggregate", "--global", g, "--update",
                                             f"{poisoned}:10", "--out", tmp / "agg-poisoned"], must_refuse=True,
         check=lambda t: "3e38" in t and "fuse.weight" in t)
    case("fed-client aggregate 3e38 + honest", [bins / "fed-client", "aggregate", "--global", g, "--update",
                                                f"{poisoned}:10", "--update", f"{honest}:10",
                                                "--out", tmp / "agg-mixed"],
         check=lambda t: "1 refused" in t or "refused" in t)
    # Model folders whose weights do not fit, or hold NaN / 3e38.
    tiny = tmp / "tiny-model"
    r = subprocess.run([str(b / "train-acenet"), "--task", "oct", "--minutes", "0.01", "--out", str(tiny)],
                       capture_output=True, cwd=ROOT)
    if r.returncode == 0 and (tiny / "config.json").exists():
        cfg = json.loads((tiny / "config.json").read_text())
        other = tmp / "model-other-config"
        shutil.copytree(tiny, other)
        cfg2 = dict(cfg, nx=cfg.get("nx", 8) * 2)
        (other / "config.json").write_text(json.dumps(cfg2))
        case("oct-segment --model weights of another config", [bins / "oct-segment", "--input", sample0, "--model",
                                                                other, "--out", tmp / "mo.npy"], must_refuse=True,
             check=lambda t: "tensor `" in t and "Shape {" not in t)
        for tag, v in (("nan", float("nan")), ("huge", 3e38)):
            bad = tmp / f"model-{tag}"
            shutil.copytree(tiny, bad)
            w = bytearray((bad / "model.bpk").read_bytes())
            w[-4:] = struct.pack("<f", v)
            (bad / "model.bpk").write_bytes(bytes(w))
            case(f"oct-segment --model {tag} weights", [bins / "oct-segment", "--input", sample0, "--model", bad,
                                                        "--out", tmp / f"m{tag}.npy"], must_refuse=True,
                 check=lambda t: "model.bpk" in t and "tensor `" in t)
    else:
        print("note: train-acenet did not make a model folder; the model-folder cases are skipped")

    counts = {}
    results = []
    for name, argv, keep, must_refuse, check in cases:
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
        if outcome == "accepted" and must_refuse:
            outcome = "silent wrong"
        elif check is not None and outcome in ("accepted", "refused") and not check(text):
            outcome = "silent wrong" if outcome == "accepted" else "unclear"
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

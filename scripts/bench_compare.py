#!/usr/bin/env python3
"""`make bench`: peerrl's update steps against the PyTorch reference (bench/reference/), in one
invocation, alternating the two for several rounds, and the ratios the performance targets are
stated in, written into docs/benchmarks.md between its `make bench` markers.

    bench_compare.py [--rounds 3] [--steps 300] [--warmup 30]

Each round runs `peerrl bench` once over TD3+BC, PIC-TD3, EDAC and EPIC (N = 10, K = 10,
EDAC's 256-256-256 networks for the ensemble family, 256-256 for TD3) and then the reference
for each of them, on synthetic data of the same sizes. Reported: per algorithm the median over
rounds of steps/s, and the ratios of those medians.
"""

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ALGOS = ["td3-bc", "pic-td3", "edac", "epic"]
BEGIN, END = "<!-- make bench: begin -->", "<!-- make bench: end -->"


def run_peerrl(steps, warmup, out):
    command = [str(ROOT / "target/release/peerrl"), "bench", "--steps", str(steps), "--warmup", str(warmup),
               "--set", "sac_n.num_critics=10", "--set", "pic.k=10", "--json", str(out)]
    for algo in ALGOS:
        command += ["--algo", algo]
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    report = json.loads(out.read_text())
    return {row["algo"]: row["steps_per_second"] for row in report["rows"]}, report


def run_reference(algo, steps, warmup, out):
    command = [str(ROOT / ".venv/bin/python"), str(ROOT / "bench/reference/torch_reference.py"), "--algo", algo,
               "--steps", str(steps), "--warmup", str(warmup), "--num-critics", "10", "--k", "10",
               "--threads", "2", "--json", str(out)]
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    return json.loads(out.read_text())


def cpu_model():
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--warmup", type=int, default=30)
    parser.add_argument("--doc", type=Path, default=ROOT / "docs/benchmarks.md")
    args = parser.parse_args()

    ours = {a: [] for a in ALGOS}
    reference = {a: [] for a in ALGOS}
    torch_version = None
    peer_index = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for round_ in range(args.rounds):
            print(f"round {round_ + 1}/{args.rounds}: peerrl", file=sys.stderr)
            rates, report = run_peerrl(args.steps, args.warmup, tmp / "peerrl.json")
            peer_index.append(report["peer_index_seconds"])
            for algo in ALGOS:
                ours[algo].append(rates[algo])
            for algo in ALGOS:
                print(f"round {round_ + 1}/{args.rounds}: reference {algo}", file=sys.stderr)
                row = run_reference(algo, args.steps, args.warmup, tmp / f"{algo}.json")
                reference[algo].append(row["steps_per_second"])
                torch_version = row["torch"]

    median = {a: statistics.median(ours[a]) for a in ALGOS}
    ref_median = {a: statistics.median(reference[a]) for a in ALGOS}
    speedup = {a: median[a] / ref_median[a] for a in ALGOS}
    cost = lambda a, b: median[b] / median[a]  # time per step of a over b
    targets = [
        ("TD3+BC vs reference", speedup["td3-bc"], ">= 4", speedup["td3-bc"] >= 4),
        ("PIC-TD3 vs reference", speedup["pic-td3"], ">= 4", speedup["pic-td3"] >= 4),
        ("PIC-TD3 time / our TD3+BC time", cost("pic-td3", "td3-bc"), "<= 1.5", cost("pic-td3", "td3-bc") <= 1.5),
        ("EDAC (N = 10) vs reference", speedup["edac"], ">= 5", speedup["edac"] >= 5),
        ("EPIC time / our EDAC time", cost("epic", "edac"), "<= 1.5", cost("epic", "edac") <= 1.5),
    ]

    lines = [
        BEGIN,
        "",
        f"Machine: {cpu_model()}, {os.cpu_count()} CPUs; torch {torch_version} with 2 threads; peerrl's release build, each update on both cores where its parts are independent (TD3's two critics, an ensemble's members).",
        f"Command: `make bench` (= `scripts/bench_compare.py --rounds {args.rounds} --steps {args.steps} --warmup {args.warmup}`); "
        "batch 256, obs 17, act 6, 1M synthetic transitions, K = 10, N = 10.",
        "",
        "| algorithm | peerrl steps/s (median) | per round | reference steps/s (median) | per round | peerrl / reference |",
        "|---|---:|---|---:|---|---:|",
    ]
    for a in ALGOS:
        lines.append(
            f"| {a} | {median[a]:.1f} | {' '.join(f'{v:.1f}' for v in ours[a])} | {ref_median[a]:.1f} | "
            f"{' '.join(f'{v:.1f}' for v in reference[a])} | {speedup[a]:.2f}× |"
        )
    lines += ["", "| target | measured | wanted | met |", "|---|---:|---|---|"]
    for name, value, wanted, met in targets:
        lines.append(f"| {name} | {value:.2f} | {wanted} | {'yes' if met else 'no'} |")
    lines += ["", f"Peer index over the 1M synthetic states: {statistics.median(peer_index):.1f} s (median of the rounds).", "", END]
    block = "\n".join(lines)

    text = args.doc.read_text()
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END, 1)[1]
        text = head + block + tail
    else:
        text = text.rstrip("\n") + "\n\n## peerrl against the PyTorch reference\n\n" + block + "\n"
    args.doc.write_text(text)
    print(block)


if __name__ == "__main__":
    main()

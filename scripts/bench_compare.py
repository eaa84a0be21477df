#!/usr/bin/env python3
"""`make bench`: peerrl's update steps against the PyTorch reference (bench/reference/), in one
invocation, alternating the two for several rounds, and the ratios the performance targets are
stated in, written into docs/benchmarks.md between the `make bench` markers of this machine's
CPU (one block per CPU model, so figures from other machines stay beside these).

    bench_compare.py [--rounds 3] [--steps 300] [--warmup 30]

Each round runs `peerrl bench` once over TD3+BC, PIC-TD3, IQL, EDAC and EPIC (N = 10, K = 10,
EDAC's 256-256-256 networks for the ensemble family, 256-256 for TD3 and IQL) and once over CQL
(CORL's 256-256-256 networks; a fifth of the steps, its step being some thirty times longer),
then the reference for each of them, on synthetic data of the same sizes. Reported: per
algorithm the median over rounds of steps/s, and the ratios of those medians.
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
ALGOS = ["td3-bc", "pic-td3", "iql", "cql", "edac", "epic"]
# Timed with a fifth of the steps (and warm-up), on both sides.
LONG_STEPS = {"cql"}


def markers(cpu):
    return f"<!-- make bench ({cpu}): begin -->", f"<!-- make bench ({cpu}): end -->"


def steps_of(algo, steps):
    return max(1, steps // 5) if algo in LONG_STEPS else steps


def run_peerrl(algos, steps, warmup, out):
    command = [str(ROOT / "target/release/peerrl"), "bench", "--steps", str(steps), "--warmup", str(warmup),
               "--set", "sac_n.num_critics=10", "--set", "pic.k=10", "--json", str(out)]
    for algo in algos:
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


def vector_extensions():
    """The widest f32 FMA vectors the CPU offers, which `gemm` picks at run time."""
    try:
        flags = next(l for l in Path("/proc/cpuinfo").read_text().splitlines() if l.startswith("flags")).split()
    except (OSError, StopIteration):
        return "vector extensions unknown"
    if "avx512f" in flags:
        return "AVX-512"
    if "avx2" in flags and "fma" in flags:
        return "AVX2 + FMA, no AVX-512"
    return "no AVX2"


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
        short = [a for a in ALGOS if a not in LONG_STEPS]
        long = [a for a in ALGOS if a in LONG_STEPS]
        for round_ in range(args.rounds):
            print(f"round {round_ + 1}/{args.rounds}: peerrl", file=sys.stderr)
            rates, report = run_peerrl(short, args.steps, args.warmup, tmp / "peerrl.json")
            peer_index.append(report["peer_index_seconds"])
            long_rates, _ = run_peerrl(long, steps_of(long[0], args.steps), steps_of(long[0], args.warmup),
                                       tmp / "peerrl-long.json")
            rates.update(long_rates)
            for algo in ALGOS:
                ours[algo].append(rates[algo])
            for algo in ALGOS:
                print(f"round {round_ + 1}/{args.rounds}: reference {algo}", file=sys.stderr)
                row = run_reference(algo, steps_of(algo, args.steps), steps_of(algo, args.warmup),
                                    tmp / f"{algo}.json")
                reference[algo].append(row["steps_per_second"])
                torch_version = row["torch"]

    median = {a: statistics.median(ours[a]) for a in ALGOS}
    ref_median = {a: statistics.median(reference[a]) for a in ALGOS}
    speedup = {a: median[a] / ref_median[a] for a in ALGOS}
    cost = lambda a, b: median[b] / median[a]  # time per step of a over b
    targets = [
        ("TD3+BC vs reference", speedup["td3-bc"], ">= 3", speedup["td3-bc"] >= 3),
        ("IQL vs reference", speedup["iql"], ">= 3", speedup["iql"] >= 3),
        ("EDAC (N = 10) vs reference", speedup["edac"], ">= 3", speedup["edac"] >= 3),
        ("PIC-TD3 time / our TD3+BC time", cost("pic-td3", "td3-bc"), "<= 1.4", cost("pic-td3", "td3-bc") <= 1.4),
        ("EPIC time / our EDAC time", cost("epic", "edac"), "<= 1.5", cost("epic", "edac") <= 1.5),
    ]

    cpu = cpu_model()
    begin, end = markers(cpu)
    lines = [
        begin,
        "",
        f"Machine: {cpu} ({vector_extensions()}), {os.cpu_count()} CPUs; torch {torch_version} with 2 threads; peerrl's release build on both cores (large matrix products, Adam and Polyak passes split over them, TD3's two critics and an ensemble's members side by side).",
        f"Command: `make bench` (= `scripts/bench_compare.py --rounds {args.rounds} --steps {args.steps} --warmup {args.warmup}`); "
        f"batch 256, obs 17, act 6, 1M synthetic transitions, K = 10, N = 10; CQL timed over {steps_of('cql', args.steps)} steps.",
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
    lines += ["", f"Peer index over the 1M synthetic states: {statistics.median(peer_index):.1f} s (median of the rounds).", "", end]
    block = "\n".join(lines)

    text = args.doc.read_text()
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        tail = rest.split(end, 1)[1]
        text = head + block + tail
    else:
        text = text.rstrip("\n") + f"\n\n## peerrl against the PyTorch reference on {cpu}\n\n" + block + "\n"
    args.doc.write_text(text)
    print(block)


if __name__ == "__main__":
    main()

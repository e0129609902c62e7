"""The robustness campaign of issue 14: seeded cases of bad inputs and faults against the real `msc`
console script, judged by tests/fuzz/oracle.py, with a table of outcomes per class.

    .venv/bin/python tests/fuzz/campaign.py --cases 1000 --seed 1 --jobs 2

Options: --classes plan,mcap (only these), --only 17,42 (only these case numbers, e.g. to rerun a
finding), --work DIR (workspace and case folders; default a fresh temporary folder), --keep (keep
every case folder, not only those with findings), --json FILE (every outcome). Exit status 0 when no
case has a finding, 1 otherwise. docs/reliability.md describes the classes and the oracle.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/, for `import fuzz`

from fuzz import generate, oracle, workspace  # noqa: E402


def run_campaign(cases: list[generate.Case], scratch: Path, jobs: int = 2, keep: bool = False,
                 progress=None) -> list[oracle.Outcome]:
    """Run the cases on ``jobs`` parallel workers (each a subprocess at a time); outcomes in case order."""
    results: dict[int, oracle.Outcome] = {}
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(oracle.run_case, case, scratch, keep): case for case in cases}
        for k, future in enumerate(as_completed(futures), 1):
            case = futures[future]
            outcome = future.result()
            results[case.index] = outcome
            if progress is not None:
                progress(k, len(cases), outcome)
    return [results[c.index] for c in cases]


def table(outcomes: list[oracle.Outcome]) -> str:
    """Outcomes per class: exit codes, then every finding kind that occurred."""
    classes = list(dict.fromkeys(o.klass for o in outcomes))
    kinds = [k for k in oracle.FINDINGS if any(k in o.findings for o in outcomes)]
    head = ["class", "cases", "exit0", "exit1", "exit2", "exit3", "signal", "skip", "slow", "findings", *kinds]
    rows = []
    for klass in classes + ["total"]:
        group = [o for o in outcomes if klass in ("total", o.klass)]
        codes = Counter(o.code for o in group if not o.skipped)
        signalled = sum(codes[c] for c in oracle.SIGNAL_CODES) + sum(n for c, n in codes.items() if c is not None and c < 0)
        row = [klass, len(group), codes[0], codes[1], codes[2], codes[3], signalled,
               sum(bool(o.skipped) for o in group), sum(o.slow for o in group), sum(bool(o.findings) for o in group)]
        row += [sum(k in o.findings for o in group) for k in kinds]
        rows.append([str(v) for v in row])
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths))]
    lines += ["  ".join(v.rjust(w) if i else v.ljust(w) for i, (v, w) in enumerate(zip(r, widths))) for r in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--classes", default="")
    parser.add_argument("--only", default="")
    parser.add_argument("--work", default="")
    parser.add_argument("--keep", action="store_true")
    parser.add_argument("--json", default="")
    args = parser.parse_args(argv)

    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="msc-campaign-"))
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    ws = workspace.build(work / "workspace")
    scratch = work / "cases"
    scratch.mkdir(exist_ok=True)
    classes = tuple(c for c in args.classes.split(",") if c) or None
    indices = [int(i) for i in args.only.split(",") if i] or range(args.cases)
    if not oracle.can_mount(scratch):
        print("note: tmpfs cannot be mounted here: the disk_full cases are skipped (enospc cases still run)",
              file=sys.stderr)
    cases = [generate.make_case(ws, args.seed, i, classes) for i in indices]
    print(f"campaign: {len(cases)} cases, seed {args.seed}, {args.jobs} jobs, work {work} "
          f"(workspace built in {time.monotonic() - t0:.0f} s)", file=sys.stderr)

    def progress(k, n, o):
        if o.findings:
            print(f"  [{k}/{n}] {o.name}: {', '.join(o.findings)} (exit {o.code}) {o.note}", file=sys.stderr)
        elif k % 50 == 0:
            print(f"  [{k}/{n}] {time.monotonic() - t0:.0f} s", file=sys.stderr)

    outcomes = run_campaign(cases, scratch, args.jobs, args.keep, progress)
    elapsed = time.monotonic() - t0
    print(table(outcomes))
    slowest = max((o.stop_s for o in outcomes if o.stop_s is not None), default=None)
    print(f"\n{len(outcomes)} cases in {elapsed:.0f} s; longest stop after a signal: "
          f"{'-' if slowest is None else f'{slowest:.2f} s'}; "
          f"longest disk-full case: {max((o.seconds for o in outcomes if o.klass == 'disk_full' and not o.skipped), default=0):.1f} s")
    findings = [o for o in outcomes if o.findings]
    for o in findings:
        print(f"\n{o.name} ({', '.join(o.findings)}), exit {o.code}, {o.seconds:.1f} s: {o.note}")
        print(f"  msc {' '.join(o.args)}   (folder {scratch / o.name})")
        for d in o.details:
            print(f"  {d}")
        tail = [line for line in o.stderr.strip().splitlines() if line][-6:]
        for line in tail:
            print(f"  | {line[:300]}")
    if args.json:
        Path(args.json).write_text(json.dumps([o.as_dict() for o in outcomes], indent=1))
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main())

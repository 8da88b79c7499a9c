"""Write benchmarks/thesis/RESULTS.md: the thesis's published results next to jaxik's.

    python benchmarks/thesis/make_results.py
    python benchmarks/thesis/make_results.py --out /tmp/thesis_out --results /tmp/RESULTS.md

Reads, for every test 1..10,

* ``out/testNN.csv`` / ``out/testNN.json``: jaxik's results (``run.py``);
* ``published/testNN.csv``: the thesis's published table, where it has one (joined on the
  thesis's Test Key: our ``thesis_key`` column = their ``key``), and the test's section of
  ``published/README.md`` (what the text states, for the figure-only tests);
* ``commentary.md``: one ``## Test N`` section per test (and an optional ``## General``
  section), merged in verbatim.

Needs only pandas (no jax): regenerate after every run.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import re
import sys

import pandas as pd

HERE = pathlib.Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:   # benchmarks/: benchkit (its table helpers need no jax)
    sys.path.insert(0, str(HERE.parent))

import benchkit  # noqa: E402

TESTS = range(1, 14)

#: quantities compared side by side, ("column", "header"); a column is shown when either side
#: has it
COMPARE = [("success_pct", "success %"), ("in_range_pct", "in-range %"), ("it_min", "it min"),
           ("it_max", "it max"), ("it_mean", "it mean"), ("it_median", "it median"),
           ("it_sd", "it sd"), ("it_mse", "it mse"), ("avg_iter_time_ms", "ms / iteration"),
           ("time_mean_ms", "time mean ms"), ("time_median_ms", "time median ms"),
           ("time_mse", "time mse")]

#: sweep tests (figures only in the thesis): (rows, column groups, values, caption)
PIVOTS = {
    2: [("mni", ["robot", "scenario"], "success_pct", "success % by MNI (GPM*: limits not in "
         "success, Fig. 6.6; GPM: limits in success, Fig. 6.8)"),
        ("mni", ["robot", "scenario"], "it_mean", "mean iterations by MNI (Fig. 6.7)"),
        ("mni", ["robot", "scenario"], "amortised_ms_per_target",
         "amortised ms per target by MNI (Fig. 6.7)")],
    4: [("mni", ["robot"], "in_range_pct", "in-range success % by MNI (Fig. 6.9)"),
        ("mni", ["robot"], "it_mean", "mean iterations by MNI (Fig. 6.10)"),
        ("mni", ["robot"], "time_median_ms", "median time per target (estimate, ms) by MNI "
         "(Fig. 6.11)"),
        ("mni", ["robot"], "amortised_ms_per_target", "amortised ms per target by MNI "
         "(Fig. 6.11, mean)")],
    6: [("damping_factor", ["robot"], "success_pct", "success % by damping factor (Fig. 6.13)"),
        ("damping_factor", ["robot"], "it_mean", "mean iterations by damping factor "
         "(Fig. 6.13)"),
        ("damping_factor", ["robot"], "amortised_ms_per_target",
         "amortised ms per target by damping factor (Fig. 6.13)")],
    7: [("mni", ["robot", "initial_damping"], "success_pct",
         "success % by MNI (rows) and initial damping factor (columns), per robot "
         "(Figs. 6.14-6.16)")],
}


def fmt(v, digits: int | None = None) -> str:
    """A table cell: integers without decimals, otherwise ``digits`` decimals (default: 3
    below 10, 2 below 100, 1 above)."""
    if v is None:
        return ""
    if isinstance(v, str):
        return v
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(f):
        return ""
    if abs(f - round(f)) < 1e-9 and abs(f) < 1e9:
        return str(int(round(f)))
    if digits is not None:
        return f"{f:.{digits}f}"
    a = abs(f)
    return f"{f:.3f}" if a < 10 else f"{f:.2f}" if a < 100 else f"{f:.1f}"


def value_digits(column: str) -> int:
    """Decimals for a pivot of ``column``: percentages and iteration counts 1, times 3."""
    return 1 if column.endswith("_pct") or column.startswith("it_") else 3


def md_table(header, rows) -> str:
    """:func:`benchkit.markdown_table` ending in a newline."""
    return benchkit.markdown_table(header, rows) + "\n"


def read_sections(path: pathlib.Path, pattern: str) -> dict:
    """``{name: text}`` for the markdown sections whose heading matches ``pattern`` (a regex
    with one group: the section name), up to the next heading of the same or a higher level."""
    if not path.exists():
        return {}
    lines = path.read_text().splitlines()
    out, cur, level, buf = {}, None, 0, []
    for line in lines:
        m = re.match(r"^(#+)\s+(.*)$", line)
        if m:
            lv = len(m.group(1))
            if cur is not None and lv <= level:
                out[cur] = "\n".join(buf).strip()
                cur = None
            mm = re.match(pattern, m.group(2))
            if mm and cur is None:
                cur, level, buf = mm.group(1), lv, []
                continue
        if cur is not None:
            buf.append(line)
    if cur is not None:
        out[cur] = "\n".join(buf).strip()
    return out


def comparison(ours: pd.DataFrame, pub: pd.DataFrame | None) -> str:
    """Rows joined on the thesis's key, cells ``thesis / jaxik``."""
    pub = pub if pub is not None else pd.DataFrame(columns=["key"])
    # the published table's columns decide which quantities are compared (ours has more, in
    # out/testNN.md); without a published table, every quantity we have
    have = pub.columns if len(pub) else ours.columns
    cols = [(c, h) for c, h in COMPARE if c in have]
    pub_idx = {str(k): r for k, r in pub.set_index("key", drop=False).iterrows()} \
        if len(pub) else {}
    header = ["key (jaxik)", "thesis key"] + [f"{h} (thesis / jaxik)" for _, h in cols]
    rows, seen = [], set()
    for _, r in ours.iterrows():
        tk = r.get("thesis_key")
        tk = "" if not isinstance(tk, str) else tk
        p = pub_idx.get(tk)
        if p is not None:
            seen.add(tk)
        cells = [r["key"], tk if p is not None else "(none)"]
        for c, _ in cols:
            d = 1 if c.endswith("_pct") else None
            a = fmt(p[c], d) if p is not None and c in p.index else ""
            b = fmt(r[c], d) if c in r.index else ""
            cells.append(f"{a or '-'} / {b or '-'}")
        rows.append(cells)
    for k, p in pub_idx.items():
        if k in seen:
            continue
        cells = ["(not run)", k] + [f"{(fmt(p[c]) if c in p.index else '') or '-'} / -"
                                    for c, _ in cols]
        rows.append(cells)
    return md_table(header, rows)


def pivots(test: int, ours: pd.DataFrame) -> str:
    out = []
    for index, groups, value, caption in PIVOTS.get(test, []):
        if index not in ours.columns or value not in ours.columns:
            continue
        if test == 7:
            for robot, sub in ours.groupby("robot", sort=False):
                p = sub.pivot_table(index=index, columns="initial_damping", values=value)
                header = [f"{robot}: MNI \\ IDF"] + [fmt(c) for c in p.columns]
                rows = [[fmt(i)] + [fmt(v, value_digits(value)) for v in p.loc[i]]
                        for i in p.index]
                out.append(f"{caption}: **{robot}**\n\n" + md_table(header, rows))
            continue
        g = [c for c in groups if c in ours.columns]
        p = ours.pivot_table(index=index, columns=g, values=value, sort=False)
        p = p.sort_index()
        names = [" ".join(str(x) for x in (c if isinstance(c, tuple) else (c,)))
                 for c in p.columns]
        header = [index] + names
        rows = [[fmt(i)] + [fmt(v, value_digits(value)) for v in p.loc[i]] for i in p.index]
        out.append(f"{caption}\n\n" + md_table(header, rows))
    return "\n".join(out)


def run_summary(out_dir: pathlib.Path) -> str:
    path = out_dir / "run_info.json"
    if not path.exists():
        path = out_dir / "run_info_quick.json"
    if not path.exists():
        return "No run_info.json: run `python benchmarks/thesis/run.py --test all` first.\n"
    info = json.loads(path.read_text())
    m = info.get("machine", {})
    runs = info.get("runs", [])
    def one(r):
        wall, cpu = r.get("total_s"), r.get("cpu_s")
        s = f"`run.py {' '.join(str(a) for a in r.get('argv') or [])}` ({fmt(wall) or '?'} s wall"
        s += f", {fmt(cpu)} s CPU" if cpu is not None else ""
        s += f", load average {r.get('machine', {}).get('load_avg')})"
        return s + (f" [{r['note']}]" if r.get("note") else "")

    inv = "; ".join(one(r) for r in runs)
    lines = [f"Results from {'QUICK sizes' if info.get('quick') else 'full sizes'}: "
             f"{info.get('total_s', float('nan')):.0f} s in all for the tests below "
             f"(compile included). Written by: {inv}.", "",
             f"Machine: {m.get('processor')}, {m.get('cpu_count')} CPUs, {m.get('platform')}; "
             f"python {m.get('python')}, jax {m.get('jax')} ({m.get('device')}, "
             f"x64={m.get('x64')}), numpy {m.get('numpy')}, pandas {m.get('pandas')}, jaxik "
             f"{m.get('jaxik')}.", ""]
    t = info.get("tests", {})
    if t:
        lines.append("Run time per test (s, compile included): " + ", ".join(
            f"{k}: {v.get('elapsed_s')}" for k, v in t.items()) + ".")
        lines.append("")
    return "\n".join(lines)


TIMING = """\
**How to read the numbers.** Each cell is `thesis / jaxik`. The thesis (MAGIKS, Python) solved
one target after another and timed each; jaxik solves the whole target set as one batch (float64
on the CPU), so its timings are *amortised*: `ms / iteration` = batch wall time / total
iterations of all targets, `time mean ms` = batch wall time / N, `time median ms` = the median
of the per-target estimates iterations_i x (ms / iteration). The batch is timed on a call that
compiled nothing (compile time is excluded; the first call's time is in `out/testNN.csv` as
`first_call_s`). All N targets are on the device at once; the tail of a batch is compacted to
256 lanes only above MNI 100, so up to MNI 100 a batch lasts as long as its slowest target.
"MSE" in the thesis is the standard error of the mean (see
`published/README.md`); `it_mse` here is sd / sqrt(N) as well. The target poses are jaxik's own
random in-limit configurations (seed 6), not the thesis's, so success rates differ by sampling
noise as well (for 1000 targets and 80 % success the standard error is 1.3 points; for
RND100, 4 points). Full tables with every column: `out/testNN.md`.
"""


def section(test: int, out_dir: pathlib.Path, pub_dir: pathlib.Path, comments: dict,
            pub_notes: dict, rel: str) -> str:
    csv = out_dir / f"test{test:02d}.csv"
    meta_path = out_dir / f"test{test:02d}.json"
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    title = meta.get("title", "")
    s = [f"## Test {test}: {title}".rstrip(": "), ""]
    if meta:
        s.append(f"Thesis: {meta.get('thesis')}. "
                 f"{'**QUICK run (reduced sizes)**. ' if meta.get('quick') else ''}"
                 f"Run time {meta.get('elapsed_s')} s.")
        s.append("")
        s.append("Settings: " + "; ".join(f"{k}: {v}" for k, v in
                                         meta.get("settings", {}).items()))
        s.append("")
    if not csv.exists():
        s.append(f"_No results: `{csv.name}` is missing (run "
                 f"`python benchmarks/thesis/run.py --test {test}`)._\n")
        ours = None
    else:
        ours = pd.read_csv(csv, keep_default_na=False, na_values=[""])
    pub_csv = pub_dir / f"test{test:02d}.csv"
    pub = pd.read_csv(pub_csv, dtype={"key": str}) if pub_csv.exists() else None
    if ours is not None:
        if pub is not None:
            s.append(f"Published table (`published/{pub_csv.name}`) joined with ours on the "
                     "thesis's Test Key:\n")
            s.append(comparison(ours, pub))
        else:
            s.append("The thesis has no results table for this test (figures only).\n")
            pv = pivots(test, ours)
            s.append(pv if pv else comparison(ours, None))
        extra = out_dir / f"test{test:02d}_report.md"  # a test's own side-by-side report
        if extra.exists():  # its own title dropped (the section has one)
            body = re.sub(r"^## .*\n", "", extra.read_text().strip() + "\n", count=1)
            s.append(body.strip() + "\n")
        figs = sorted(out_dir.glob(f"test{test:02d}_*.png"))
        if figs:
            s.append("Figures: " + ", ".join(f"[{f.name}]({rel}/{f.name})" for f in figs))
            s.append("")
            for f in figs:
                s.append(f"![{f.name}]({rel}/{f.name})")
            s.append("")
        s.append(f"Full table: [`{csv.name}`]({rel}/{csv.name}), "
                 f"[`test{test:02d}.md`]({rel}/test{test:02d}.md).\n")
    note = pub_notes.get(str(test))
    if pub is None and note:
        s.append("What the thesis states (from `published/README.md`):\n")
        s.append("\n".join("> " + line if line else ">" for line in note.splitlines()))
        s.append("")
    s.append("### Commentary\n")
    s.append(comments.get(str(test), "_No commentary yet (add a `## Test "
                          f"{test}` section to commentary.md)._"))
    s.append("")
    return "\n".join(s)


#: measured tables beyond the ten tests, in out/: (file stem, title, how it was made)
BEYOND = [
    ("strategies", "Multi-start strategies at 10,000 targets (issue 5)",
     "`python benchmarks/bench_solve.py --only strategies --n 10000` (table copied from its "
     "output)"),
    ("best_settings", "Best settings: jaxik's recommended configuration on seven robots",
     "`python benchmarks/thesis/best_settings.py`"),
    ("scaling", "Scaling with the number of targets (PR2 arm)",
     "`python benchmarks/thesis/scaling.py`"),
    ("peers", "Peer comparison: roboticstoolbox-python ik_LM",
     "`python benchmarks/bench_peers.py --seed 581831 --repeat 3 --out benchmarks/thesis/out` "
     "(installs roboticstoolbox-python on demand)"),
]


def beyond(out_dir: pathlib.Path, commentary: pathlib.Path) -> list:
    """Sections for the measured tables of :data:`BEYOND` that exist in ``out_dir``, each with
    the commentary section of the same title stem (``## Beyond: <stem>``) when present."""
    notes = read_sections(commentary, r"Beyond: (\w+)")
    parts = []
    for stem, title, how in BEYOND:
        f = out_dir / f"{stem}.md"
        if not f.exists():
            continue
        body = f.read_text().strip()
        body = re.sub(r"^# .*\n", "", body)  # the file's own title
        body = re.sub(r"^(#+) ", lambda m: "#" * (len(m.group(1)) + 2) + " ", body,
                      flags=re.M)
        parts += [f"## {title}", "", f"Made by {how}.", "", body, ""]
        if stem in notes:
            parts += ["### Commentary", "", notes[stem], ""]
    return parts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=pathlib.Path, default=HERE / "out",
                    help="directory with run.py's results")
    ap.add_argument("--published", type=pathlib.Path, default=HERE / "published")
    ap.add_argument("--commentary", type=pathlib.Path, default=HERE / "commentary.md")
    ap.add_argument("--results", type=pathlib.Path, default=HERE / "RESULTS.md")
    args = ap.parse_args(argv)
    # commentary.md, then any commentary_*.md beside it (one per group of experiments)
    extra = sorted(args.commentary.parent.glob(args.commentary.stem + "_*.md"))
    comments = {}
    for path in [args.commentary] + extra:
        comments.update(read_sections(path, r"Test (\d+)\b"))
    general = read_sections(args.commentary, r"(General)\b").get("General", "")
    notes = read_sections(args.published / "README.md", r"Test (\d+)\b")
    try:
        rel = str(args.out.resolve().relative_to(args.results.resolve().parent))
    except ValueError:
        rel = str(args.out.resolve())
    parts = ["# jaxik vs. the thesis: the experiments of chapter 6 (Tests 1-13)",
             "",
             "Generated by `python benchmarks/thesis/make_results.py` from `out/testNN.csv` "
             "(written by `python benchmarks/thesis/run.py --test all`), the transcribed "
             "published tables in `published/` and the commentary in `commentary.md`. Do not "
             "edit by hand.", "",
             run_summary(args.out), TIMING]
    if general:
        parts += ["## General remarks", "", general, ""]
    headline = read_sections(args.commentary, r"(Headline)\b").get("Headline", "")
    if headline:
        parts[4:4] = ["## Headline", "", headline, ""]
    for t in TESTS:
        parts.append(section(t, args.out, args.published, comments, notes, rel))
    parts += beyond(args.out, args.commentary)
    args.results.write_text("\n".join(parts))
    print(f"wrote {args.results}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The documentation runs: every code block of README.md and docs/*.md is executed.

* ``python`` blocks: all blocks of one page run in order in one namespace (a later block uses
  the names of an earlier one), in a temporary directory of its own. The pages run one after
  another in one Python subprocess (:class:`PageRuns`: one import of jax, and the compiled
  programs that pages share are kept). Tracebacks name the page and its line (the code is
  compiled with the page as file name and its own line numbers). ``JAX_ENABLE_X64`` is
  removed from the subprocess's environment and float64 is switched off again before each
  page, so a page computes in float32 unless its code enables float64 itself, as a reader's
  would; XLA flags are left as they are.
* ``bash`` blocks: run by ``bash -euo pipefail`` in the same directory, at their place in the
  page's order (so a python block can write the file a command reads), with ``jaxik`` the
  console script of this interpreter (``python -m jaxik.cli``). A runnable bash block holds
  ``jaxik`` commands only.
* ``bash no-run`` / ``python no-run``: blocks that cannot run here (installing the package,
  the whole test suite, several hosts with a coordinator, several devices, which need XLA
  flags set before jax starts). They are skipped deliberately, each page says why in its text,
  and :data:`NO_RUN` lists how many each page may have, so the skipped set cannot grow
  silently.

Examples state values with ``assert``; a ``# ->`` comment (an output nobody checks) fails the
structure test. The pages run in two such processes (``JAXIK_DOCS_JOBS``; one inside a
pytest-xdist worker, whose sibling already uses the other core).
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import subprocess
import sys
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
NAMES = [p.relative_to(ROOT).as_posix() for p in PAGES]
#: the order the pages start in: the README first (it compiles the programs most pages share,
#: which the tests' persistent compilation cache then serves), the pages that share none next,
#: the command-line page last; pages not named here start in between
FIRST = ["README.md", "docs/kinematics.md", "docs/metrics.md", "docs/solvers-and-keys.md",
         "docs/analytic-pr2.md"]
LAST = ["docs/cli.md"]

#: the info strings a block may have
LANGS = {"python", "bash"}
NO_RUN_FLAG = "no-run"
#: how many no-run blocks each page may have (the rest have none)
NO_RUN = {"README.md": 1, "docs/development.md": 1, "docs/scale-out.md": 2,
          "docs/collision.md": 1}
#: the README is the front door, not the manual
README_MAX_LINES = 200
#: seconds one page may take
PAGE_TIMEOUT = 420

FENCE = re.compile(r"^(\s*)```(.*)$")
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def blocks(path: pathlib.Path) -> list[dict]:
    """The fenced code blocks of a page: ``line`` (1-based line of the first code line),
    ``lang``, ``flags`` (the rest of the info string) and ``text``."""
    out, cur = [], None
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        m = FENCE.match(line)
        if cur is None and m:
            info = m.group(2).split()
            cur = dict(line=i + 1, indent=len(m.group(1)), lang=info[0] if info else "",
                       flags=info[1:], lines=[])
        elif cur is not None and m and not m.group(2).strip():
            cur["text"] = "\n".join(cur.pop("lines")) + "\n"
            out.append(cur)
            cur = None
        elif cur is not None:
            cur["lines"].append(line)
    assert cur is None, f"{path}: a code block opened at line {cur['line'] - 1} is not closed"
    return out


def runnable(b: dict) -> bool:
    return NO_RUN_FLAG not in b["flags"]


def shell_commands(text: str) -> list[str]:
    """The commands of a bash block (continuation lines joined, comments and blank lines
    dropped)."""
    cmds, cur = [], ""
    for line in text.splitlines():
        if not cur and (not line.strip() or line.lstrip().startswith("#")):
            continue
        cur += line.rstrip()
        if cur.endswith("\\"):
            cur = cur[:-1] + " "
            continue
        cmds.append(cur.strip())
        cur = ""
    if cur:
        cmds.append(cur.strip())
    return cmds


# --------------------------------------------------------------------- structure (cheap)
@pytest.mark.parametrize("name", NAMES)
def test_blocks_are_recognised(name):
    page = ROOT / name
    bs = blocks(page)
    skipped = 0
    for b in bs:
        where = f"{name}:{b['line'] - 1}"
        assert b["indent"] == 0, f"{where}: code fences start at the beginning of a line"
        assert b["lang"] in LANGS, f"{where}: info string {b['lang']!r}, expected one of {LANGS}"
        assert set(b["flags"]) <= {NO_RUN_FLAG}, f"{where}: unknown flags {b['flags']}"
        if not runnable(b):
            skipped += 1
            continue
        if b["lang"] == "python":
            assert "# ->" not in b["text"], f"{where}: state values with assert, not '# ->'"
        else:
            for cmd in shell_commands(b["text"]):
                assert cmd.split()[0] == "jaxik", \
                    f"{where}: a runnable bash block runs jaxik commands only, got {cmd!r}"
    assert skipped == NO_RUN.get(name, 0), \
        f"{name}: {skipped} no-run blocks, expected {NO_RUN.get(name, 0)} (see NO_RUN)"


def test_readme_is_short_and_links_every_page():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= README_MAX_LINES
    docs = {p.relative_to(ROOT).as_posix() for p in PAGES[1:]}
    assert docs, "docs/*.md pages missing"
    linked = {t.split("#")[0] for t in LINK.findall(text)}
    assert docs <= linked, f"README does not link {sorted(docs - linked)}"
    # the test command is the one .ci/run runs
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    cmd = 'pip install ".[test]" && python -m pytest'
    assert cmd in ci and cmd in text


@pytest.mark.parametrize("name", NAMES)
def test_links_resolve(name):
    page = ROOT / name
    for target in LINK.findall(page.read_text(encoding="utf-8")):
        if re.match(r"[a-z]+://", target) or target.startswith("#"):
            continue
        path = (page.parent / target.split("#")[0]).resolve()
        assert path.exists(), f"{name}: link to {target} does not resolve"


# --------------------------------------------------------------------- running the pages
RUNNER = r'''
import io, json, os, signal, subprocess, sys, time, traceback
pages = json.load(open(sys.argv[1], encoding="utf-8"))
prelude = 'jaxik() { "%s" -m jaxik.cli "$@"; }\n' % sys.executable
real_stdout = sys.stdout


def on_alarm(signum, frame):
    raise TimeoutError(f"the page ran past {pages[0]['timeout']} s")


signal.signal(signal.SIGALRM, on_alarm)
for spec in pages:
    os.chdir(spec["workdir"])
    if "jax" in sys.modules:   # a page starts as a reader's would: float32 unless it says so
        sys.modules["jax"].config.update("jax_enable_x64", False)
    ns = {"__name__": "__main__"}
    out = io.StringIO()
    sys.stdout = sys.stderr = out
    rc, t_page = 0, time.perf_counter()
    signal.alarm(spec["timeout"])
    try:
        for b in spec["blocks"]:
            t0 = time.perf_counter()
            print(f"=== {spec['page']}:{b['line'] - 1} ({b['lang']})", flush=True)
            if b["lang"] == "python":
                exec(compile("\n" * (b["line"] - 1) + b["text"], spec["page"], "exec"), ns)
            else:
                r = subprocess.run(["bash", "-euo", "pipefail", "-c", prelude + b["text"]],
                                   stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
                print(r.stdout, flush=True)
                if r.returncode:
                    raise SystemExit(f"{spec['page']}:{b['line'] - 1}: bash block exited "
                                     f"with {r.returncode}")
            print(f"=== {time.perf_counter() - t0:.1f} s", flush=True)
    except BaseException:
        rc = 1
        traceback.print_exc(file=out)
    finally:
        signal.alarm(0)
        sys.stdout, sys.stderr = real_stdout, sys.__stderr__
    result = dict(rc=rc, out=out.getvalue(), seconds=time.perf_counter() - t_page,
                  blocks=len(spec["blocks"]))
    tmp = os.path.join(spec["workdir"], "result.json.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(result, f)
    os.replace(tmp, os.path.join(spec["workdir"], "result.json"))
    print(f"{spec['page']}: rc {rc} in {result['seconds']:.1f} s", file=real_stdout, flush=True)
'''


def _jobs() -> int:
    if os.environ.get("JAXIK_DOCS_JOBS"):
        return max(1, int(os.environ["JAXIK_DOCS_JOBS"]))
    if os.environ.get("PYTEST_XDIST_WORKER"):
        return 1
    return max(1, min(2, os.cpu_count() or 1))


class PageRuns:
    """The selected pages run in :func:`_jobs` Python processes, each running its share of the
    pages one after another (one import of jax, and the compiled programs that pages share kept
    in memory). Every page has its own namespace, working directory, float32 start and
    :data:`PAGE_TIMEOUT`; its result is a file in its working directory."""

    def __init__(self, order: list[str], base: pathlib.Path):
        self.dirs = {n: base / n.replace("/", "_").replace(".md", "") for n in order}
        env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
        self.procs, self.proc_of = [], {}
        jobs = _jobs()
        for j in range(jobs):
            share = order[j::jobs]
            if not share:
                continue
            specs = []
            for n in share:
                self.dirs[n].mkdir(parents=True, exist_ok=True)
                specs.append(dict(page=str(ROOT / n), workdir=str(self.dirs[n]),
                                  timeout=PAGE_TIMEOUT,
                                  blocks=[b for b in blocks(ROOT / n) if runnable(b)]))
            spec = base / f"pages-{j}.json"
            spec.write_text(json.dumps(specs), encoding="utf-8")
            log = open(base / f"pages-{j}.log", "w+", encoding="utf-8")
            proc = subprocess.Popen([sys.executable, "-c", RUNNER, str(spec)], cwd=base,
                                    env=env, stdout=log, stderr=subprocess.STDOUT, text=True)
            self.procs.append((proc, log))
            for n in share:
                self.proc_of[n] = len(self.procs) - 1

    def result(self, name: str) -> dict:
        path = self.dirs[name] / "result.json"
        proc, log = self.procs[self.proc_of[name]]
        while not path.exists():
            if proc.poll() is not None and not path.exists():
                log.seek(0)
                return dict(rc=-1, seconds=0.0, blocks=-1,
                            out=f"the pages' process exited with {proc.returncode} before "
                                f"{name} ended:\n{log.read()[-6000:]}")
            time.sleep(0.2)
        return json.loads(path.read_text(encoding="utf-8"))

    def close(self):
        for proc, log in self.procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
            log.close()


@pytest.fixture(scope="module")
def page_runs(request, tmp_path_factory):
    """The selected pages (README first, the command-line page last), started at once."""
    selected = {it.callspec.params["name"] for it in request.session.items
                if it.originalname == "test_page_runs" and hasattr(it, "callspec")}
    rank = {n: i for i, n in enumerate(FIRST)}
    rank.update({n: len(NAMES) + i for i, n in enumerate(LAST)})
    order = sorted((n for n in NAMES if n in selected), key=lambda n: rank.get(n, len(FIRST)))
    runs = PageRuns(order, tmp_path_factory.mktemp("docs"))
    yield runs
    runs.close()


@pytest.mark.parametrize("name", NAMES)
def test_page_runs(name, page_runs):
    r = page_runs.result(name)
    if r["blocks"] == 0:   # a page of prose and tables (docs/performance.md)
        return
    assert r["rc"] == 0, f"{name} failed after {r['seconds']:.0f} s:\n{r['out'][-6000:]}"
    print(f"{name}: {r['blocks']} blocks in {r['seconds']:.1f} s")   # shown with -s / -rP

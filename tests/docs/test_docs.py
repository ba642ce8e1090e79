"""Every documented command and snippet, run and compared with what the page shows.

The pages are README.md and every Markdown file under docs/. In each page, in order:

* a ``console`` block is a list of commands (lines starting with ``$ ``), each followed by
  the output it prints (stdout and stderr together). The command runs in a fresh folder of
  the page (with ``examples/`` of the repository linked into it; the page's earlier blocks
  ran there before) and its output must match: line by line, trailing blanks aside. In an
  expected line ``[...]`` stands for any text (a time, a path of the machine); a line that is
  only ``[...]`` stands for any number of lines; ``[X ± T]`` stands for a number within
  ``T`` of ``X`` (a number that depends on the trajectory after its first events, which
  rounding decides: the page states the spread it allows, see docs/numerics.md). A command
  whose output shows ``bitrate-etc: error:`` must exit 2, every other one 0. A command shown
  without output is run and must exit 0.
* a ``python`` block is executed as a main script (the page's blocks share one namespace,
  in the page's folder); when a plain block (no language) follows it with only blank lines
  between, that block is what the snippet must print, compared as above.
* ``<!-- docs-test: skip: REASON -->`` on the line before a block leaves it out (the
  install commands, which need a new virtual environment and the network).

Commands made of pipelines (``|``), ``&&`` and a final ``> FILE`` run their ``bitrate-etc``
stages in this process (the command line's ``main``) and the others (``sed``, ``jq``,
``grep``) as processes, words as the shell splits them (no globbing); anything else goes
through bash with this interpreter's ``bin`` first on PATH. ``bitrate-etc
reproduce --out DIR`` is the session's run of the ``reproduced`` fixture (tests/conftest.py):
its output, with its folder copied to DIR.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
SKIP = re.compile(r"^<!--\s*docs-test:\s*skip\b.*-->\s*$")
FENCE = re.compile(r"^```(\S*)\s*$")
ANY = "[...]"
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
#: ``[X ± T]`` in an expected line: any number within T of X
TOLERANCE = re.compile(rf"\[\s*({_NUMBER})\s*±\s*({_NUMBER})\s*\]")


@dataclass
class Block:
    page: Path
    line: int  # 1-based line of the opening fence
    lang: str
    text: str
    skip: bool = False
    output: str | None = None  # python: the plain block that follows it


@dataclass
class Command:
    line: int
    cmd: str
    expected: list[str] = field(default_factory=list)


def blocks(page: Path) -> list[Block]:
    lines = page.read_text(encoding="utf-8").splitlines()
    out: list[Block] = []
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        start, lang = i, m.group(1)
        j = i + 1
        while j < len(lines) and not lines[j].startswith("```"):
            j += 1
        prev = next((lines[k] for k in range(start - 1, -1, -1) if lines[k].strip()), "")
        b = Block(page, start + 1, lang, "\n".join(lines[start + 1 : j]), bool(SKIP.match(prev)))
        if out and out[-1].lang == "python" and lang == "" and out[-1].end == start:  # type: ignore[attr-defined]
            out[-1].output = b.text
        else:
            out.append(b)
        k = j + 1
        while k < len(lines) and not lines[k].strip():
            k += 1
        b.end = k  # type: ignore[attr-defined]  # the first non-blank line after the block
        i = j + 1
    return [b for b in out if b.lang in ("console", "python")]


def commands(block: Block) -> list[Command]:
    out: list[Command] = []
    for k, line in enumerate(block.text.splitlines()):
        if line.startswith("$ "):
            out.append(Command(block.line + 1 + k, line[2:]))
        elif out:
            out[-1].expected.append(line)
        elif line.strip() and not line.startswith("#"):  # comments may precede the commands
            raise AssertionError(f"{block.page.name}:{block.line}: output before any command")
    return out


@dataclass(frozen=True)
class _Line:
    """One expected line as a regular expression, with the tolerances of its numbers."""

    pattern: re.Pattern[str]
    tolerances: tuple[tuple[float, float], ...]  # (X, T) of each [X ± T], in order

    @classmethod
    def of(cls, expected: str) -> _Line:
        parts, tolerances = [], []
        for i, piece in enumerate(TOLERANCE.split(expected.rstrip())):
            if i % 3 == 0:  # text between the markers, with its [...]
                parts.append(".*?".join(map(re.escape, piece.split(ANY))))
            elif i % 3 == 1:
                parts.append(f"({_NUMBER})")
                tolerances.append((float(piece), 0.0))
            else:
                tolerances[-1] = (tolerances[-1][0], float(piece))
        return cls(re.compile("".join(parts)), tuple(tolerances))

    def match(self, actual: str) -> bool:
        m = self.pattern.fullmatch(actual)
        if m is None:
            return False
        return all(abs(float(m.group(k + 1)) - x) <= t for k, (x, t) in enumerate(self.tolerances))


def matches(expected: list[str], actual: list[str]) -> bool:
    """``expected`` (with ``[...]`` and ``[X ± T]`` placeholders) against ``actual``, line by
    line."""
    pats = [None if e.strip() == ANY else _Line.of(e) for e in expected]
    memo: dict[tuple[int, int], bool] = {}

    def go(i: int, j: int) -> bool:
        if (i, j) in memo:
            return memo[i, j]
        if i == len(pats):
            r = j == len(actual)
        elif pats[i] is None:
            r = go(i + 1, j) or (j < len(actual) and go(i, j + 1))
        else:
            p = pats[i]
            r = j < len(actual) and p is not None and p.match(actual[j]) and go(i + 1, j + 1)
        memo[i, j] = r
        return r

    return go(0, 0)


def _lines(text: str) -> list[str]:
    out = [x.rstrip() for x in text.splitlines()]
    while out and not out[-1]:
        out.pop()
    return out


def _tokens(cmd: str) -> list[str] | None:
    """The words and operators of ``cmd``, or None when it needs a real shell."""
    lex = shlex.shlex(cmd, posix=True, punctuation_chars="|&;<>()")
    lex.commenters = "#"
    lex.whitespace_split = True
    words = list(lex)
    if any(w in (";", "<", "(", ")", "||", "&", ">>") for w in words) or any(
        c in cmd.split("#")[0] for c in "$`"
    ):
        return None
    return words


def _split(words: list[str], op: str) -> list[list[str]]:
    out: list[list[str]] = [[]]
    for w in words:
        if w == op:
            out.append([])
        else:
            out[-1].append(w)
    return out


def _stage(argv: list[str], stdin: str, cwd: Path) -> tuple[int, str, str]:
    """One command of a pipeline: ``bitrate-etc`` in this process, anything else outside."""
    if argv[0] != "bitrate-etc":
        p = subprocess.run(argv, input=stdin, cwd=cwd, capture_output=True, text=True, timeout=600)
        return p.returncode, p.stdout, p.stderr
    from bitrate_etc.cli import main

    out, err, old = io.StringIO(), io.StringIO(), Path.cwd()
    saved = sys.stdin
    os.chdir(cwd)
    sys.stdin = io.StringIO(stdin)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main(argv[1:])
    finally:
        sys.stdin = saved
        os.chdir(old)
    return rc, out.getvalue(), err.getvalue()


def run(cmd: str, cwd: Path, reproduced: Callable[[], tuple[int, str, Path]]) -> tuple[int, str]:
    """``cmd`` in ``cwd``: its exit status and what it printed (stdout and stderr)."""
    words = _tokens(cmd)
    if words is None:  # bash, with this environment's commands first on PATH
        env = dict(
            os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"
        )
        p = subprocess.run(
            ["bash", "-c", cmd],
            cwd=cwd,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            timeout=600,
        )
        return p.returncode, p.stdout
    if (
        words[:2] == ["bitrate-etc", "reproduce"]
        and "--out" in words
        and len(words) == len([w for w in words if w not in "|&>"])
    ):
        rc, out, folder = reproduced()  # the session's run: the same output, the same files
        target = words[words.index("--out") + 1]
        skip = {"runs"} if "--no-runs" in words else set()
        shutil.copytree(folder, cwd / target, ignore=lambda d, names: sorted(skip & set(names)))
        return rc, out.replace(str(folder), target)
    printed, rc = "", 0
    for parts in _split(words, "&&"):  # a && b: b runs when a succeeded
        sink = None
        if len(parts) >= 2 and parts[-2] == ">":
            sink, parts = cwd / parts[-1], parts[:-2]
        stdin = ""
        for argv in _split(parts, "|"):
            rc, stdin, err = _stage(argv, stdin, cwd)
            printed += err
        if sink is not None:
            sink.write_text(stdin, encoding="utf-8")
        else:
            printed += stdin
        if rc != 0:
            break
    return rc, printed


def _reproduced(request: pytest.FixtureRequest) -> tuple[int, str, Path]:
    rc, out, err, folder, _ = request.getfixturevalue("reproduced")
    return rc, out + err, folder


def _check(where: str, expected: list[str], out: str) -> str | None:
    if not expected or matches(expected, _lines(out)):
        return None
    return f"{where}: output differs\n--- shown\n" + "\n".join(expected) + "\n--- got\n" + out


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_page(
    page: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, request: pytest.FixtureRequest
) -> None:
    found = [b for b in blocks(page) if not b.skip]
    if not found:
        pytest.skip("no console or python block")
    monkeypatch.setenv("COLUMNS", "80")
    cwd = tmp_path / "page"
    cwd.mkdir()
    (cwd / "examples").symlink_to(ROOT / "examples")
    problems: list[str] = []
    # "__main__": the snippets guarded by `if __name__ == "__main__"` run too
    namespace: dict[str, object] = {"__name__": "__main__"}
    for b in found:
        where = f"{page.relative_to(ROOT)}:{b.line}"
        if b.lang == "console":
            for c in commands(b):
                rc, out = run(c.cmd, cwd, lambda: _reproduced(request))
                want = 2 if any(e.startswith("bitrate-etc: error:") for e in c.expected) else 0
                at = f"{page.relative_to(ROOT)}:{c.line} `{c.cmd}`"
                if rc != want:
                    problems.append(f"{at}: exit {rc}, expected {want}\n{out}")
                elif (bad := _check(at, c.expected, out)) is not None:
                    problems.append(bad)
        else:
            buf = io.StringIO()
            monkeypatch.chdir(cwd)
            try:
                with contextlib.redirect_stdout(buf):
                    exec(compile(b.text, where, "exec"), namespace)
            except Exception as exc:  # the page's later blocks may still run
                problems.append(f"{where}: the snippet raised {type(exc).__name__}: {exc}")
                continue
            import matplotlib.pyplot as plt

            plt.close("all")
            expected = _lines(b.output) if b.output is not None else []
            if (bad := _check(where, expected, buf.getvalue())) is not None:
                problems.append(bad)
    assert not problems, "\n\n".join(problems)


def test_the_matcher() -> None:
    assert matches(["a [...] c"], ["a bb c"])
    assert not matches(["a [...] c"], ["a bb d"])
    assert matches(["x", ANY, "y"], ["x", "1", "2", "y"])
    assert matches(["x", ANY, "y"], ["x", "y"])
    assert not matches(["x", "y"], ["x", "1", "y"])
    assert not matches(["x"], ["x", "extra"])
    assert matches(["[18 ± 1] transmissions"], ["17 transmissions"])
    assert matches(["[18 ± 1] transmissions"], ["19 transmissions"])
    assert not matches(["[18 ± 1] transmissions"], ["20 transmissions"])
    assert matches(["mean [2.3 ± 0.1] / [1.4 ± 0.6] s"], ["mean 2.2 / 0.8 s"])
    assert not matches(["mean [2.3 ± 0.1] / [1.4 ± 0.6] s"], ["mean 2.2 / 2.01 s"])
    assert matches(["margin [1e-12 ± 1e-12], [...]"], ["margin 8.00e-13, at t = 3"])
    assert not matches(["[5 ± 1] bits"], ["5.x bits"])
    assert not matches(["[5 ± 1] bits"], ["bits"])


def test_reproduction_page_is_the_tools_report(reproduced) -> None:  # type: ignore[no-untyped-def]
    """docs/reproduction.md is what scripts/make_reproduction_doc.py writes from the report of
    `bitrate-etc reproduce` today: word for word, with the design constants, the headline and
    every verdict, but for the versions, the time it took and the numbers that depend on the
    trajectory after its first events (another machine rounds otherwise); of those, each
    ensemble median the page shows lies within the central 95 % range the tool finds here."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "make_reproduction_doc", ROOT / "scripts" / "make_reproduction_doc.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    rc, *_, folder, _ = reproduced
    assert rc == 0
    ours = mod.normalized(mod.doc_text((folder / "report.md").read_text(encoding="utf-8")))
    page = mod.normalized((ROOT / "docs" / "reproduction.md").read_text(encoding="utf-8"))
    assert page == ours, (
        "docs/reproduction.md is stale: run python scripts/make_reproduction_doc.py"
    )
    shown = mod.sensitive_rows((ROOT / "docs" / "reproduction.md").read_text(encoding="utf-8"))
    found = mod.sensitive_rows((folder / "report.md").read_text(encoding="utf-8"))
    assert shown.keys() == found.keys() and shown
    for key, cells in found.items():
        median, central = float(shown[key][6]), cells[7].split(" – ")
        assert float(central[0]) <= median <= float(central[1]), (key, median, central)

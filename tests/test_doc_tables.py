"""The benchmark tables of docs/performance.md against the result files they quote.

Each fenced table (a header row of column names, then rows of numbers) is described by a
:class:`Table`: the files its rows come from, the columns that pick the file's row (e.g.
level and ranks) and, for every column, the value in the row of the file (a key of the
row or a quantity computed from it, such as tan/fac = tangent_s / factor_s).  A cell must
be that value formatted with as many decimals as the cell has, which is how the benchmarks
print it (``benchmarks/assembly.py``, ``buckle.py``, ``continuation.py``); a table row
that no row of the files matches fails as a mismatch does, with the doc's line and the file.

Checked (docs/performance.md):

* the ``benchmarks/assembly.py`` table and its "2-rank speed-up" lines:
  ``benchmarks/results/assembly.json``;
* the ``benchmarks/buckle.py`` table: ``buckle.json`` (block) and
  ``buckle_krylovschur.json``;
* the ``benchmarks/continuation.py`` table: ``continuation.json`` (level 5) and
  ``continuation_level6.json``;
* of the Markdown table "How it got there" (level 5, code history), the "(now)" row only:
  its first wall time, its factorisations and its first step/fact are those of
  ``continuation.json``.

Unchecked: the other rows of that history table, and the second numbers of its "(now)"
row (109.8 s, 6.65): they are earlier runs of earlier code, in no result file.  The prose
numbers (earlier runs, profiles) are not checked either.  ``sweep.json``,
``buckling_convergence.json``, ``orthotropic_buckling*.json`` and
``continuation_study.json`` are quoted by no table of docs/performance.md (the other
docs quote them).

:func:`test_every_table_of_the_doc_is_known` fails on a table added to the doc that is
neither checked here nor listed in :data:`UNCHECKED`.

Plain JSON and text only (no PETSc, no xarray): well under a second.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field

import pytest

from conftest import ROOT

DOC = "docs/performance.md"
RESULTS = "benchmarks/results"


def _doc_lines() -> list[str]:
    with open(os.path.join(ROOT, DOC), encoding="utf-8") as fh:
        return fh.read().splitlines()


def _fenced_blocks() -> list[tuple[int, list[str]]]:
    """(line number of the first line inside the fence, the lines) of each fenced block."""
    blocks, start, body = [], None, []
    for n, line in enumerate(_doc_lines(), start=1):
        if line.startswith("```"):
            if start is None:
                start, body = n + 1, []
            else:
                blocks.append((start, body))
                start = None
        elif start is not None:
            body.append(line)
    assert start is None, f"{DOC}: unclosed ``` block from line {start - 1}"
    return blocks


def _pipe_tables() -> list[tuple[int, list[str]]]:
    """(line number of the header, the rows) of each Markdown ``| ... |`` table."""
    tables, lines = [], _doc_lines()
    n = 0
    while n < len(lines):
        if lines[n].startswith("|"):
            start = n
            while n < len(lines) and lines[n].startswith("|"):
                n += 1
            tables.append((start + 1, lines[start:n]))
        n += 1
    return tables


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _rows(name: str) -> list[dict]:
    with open(os.path.join(ROOT, RESULTS, name), encoding="utf-8") as fh:
        return json.load(fh)["rows"]


def _decimals(cell: str) -> int:
    return len(cell.split(".")[1]) if "." in cell else 0


def _same(cell: str, value) -> tuple[bool, str]:
    """Whether the doc's ``cell`` is ``value`` printed to the cell's decimals (and that)."""
    if isinstance(value, str):
        return cell == value, value
    want = f"{value:.{_decimals(cell)}f}"
    return cell == want, want


def _col(key: str) -> Callable[[dict], object]:
    return lambda r: r[key]


@dataclass
class Table:
    """A fenced table of the doc and where its numbers come from."""

    name: str
    header: list[str]            # column names, as the doc's header row spells them
    files: list[str]             # result files under benchmarks/results (rows united)
    keys: list[str]              # columns that pick the file's row
    columns: dict[str, Callable[[dict], object]]  # column -> its value from a file row
    fixed: dict = field(default_factory=dict)      # what every quoted row must have
    text: tuple[str, ...] = ()   # columns of words, not numbers
    extra: Callable | None = None  # check of the block's other lines, see _speed_ups

    @property
    def header_line(self) -> str:
        return " ".join(self.header)


def _speed_ups(line: str, rows: list[tuple[str, dict]]) -> str | None:
    """The mismatch of an assembly "level L: 2-rank speed-up" line (None if it agrees)."""
    m = re.fullmatch(r"level (\d+): 2-rank speed-up\s+tangent (\S+)x\s+residual (\S+)x",
                     line.strip())
    if m is None:
        return "not a table row nor a speed-up line"
    level = int(m[1])
    by = {r["ranks"]: (f, r) for f, r in rows if r["level"] == level}
    if 1 not in by or 2 not in by:
        return f"level {level}: no 1-rank and 2-rank rows in {sorted({f for f, _ in rows})}"
    (f1, r1), (_, r2) = by[1], by[2]
    out = []
    for cell, what in ((m[2], "tangent_s"), (m[3], "residual_s")):
        ok, want = _same(cell, r1[what] / r2[what])
        if not ok:
            out.append(f"{what} speed-up: doc {cell}, {RESULTS}/{f1} gives {want}")
    return "; ".join(out) or None


TABLES = [
    Table(
        name="assembly",
        header=["level", "ranks", "dofs", "residual", "tangent", "(kernel)", "factor",
                "refactor", "solve", "tan/fac", "res/fac", "refac/solve", "mem MiB"],
        files=["assembly.json"],
        keys=["level", "ranks"],
        columns={
            "level": _col("level"), "ranks": _col("ranks"), "dofs": _col("dofs"),
            "residual": _col("residual_s"), "tangent": _col("tangent_s"),
            "(kernel)": _col("tangent_kernel_s"), "factor": _col("factor_s"),
            "refactor": _col("refactor_numeric_s"), "solve": _col("solve_s"),
            "tan/fac": lambda r: r["tangent_s"] / r["factor_s"],
            "res/fac": lambda r: r["residual_s"] / r["factor_s"],
            "refac/solve": lambda r: r["refactor_numeric_s"] / r["solve_s"],
            "mem MiB": _col("peak_memory_MiB"),
        },
        fixed={"quadrature": 3},  # "the default 3-point quadrature"
        extra=_speed_ups,
    ),
    Table(
        name="buckle",
        header=["eigensolver", "ranks", "modes", "buckle s", "factor s", "ratio",
                "p_1/p_ci"],
        files=["buckle.json", "buckle_krylovschur.json"],
        keys=["eigensolver", "ranks"],
        columns={
            "eigensolver": _col("eigensolver"), "ranks": _col("ranks"),
            "modes": _col("modes"), "buckle s": _col("buckle_s"),
            "factor s": _col("factor_s"), "ratio": _col("ratio"),
            "p_1/p_ci": _col("p_low_over_pci"),
        },
        # "R/h = 100, level 6 (122,886 dofs), `--nev 40`"
        fixed={"level": 6, "slenderness": 100.0, "dofs": 122886, "nev": 40},
        text=("eigensolver",),
    ),
    Table(
        name="continuation",
        header=["level", "dofs", "ranks", "wall s", "steps", "Newton", "factor", "p_c/p_ci",
                "t_fact s", "step/fact", "(its+1)"],
        files=["continuation.json", "continuation_level6.json"],
        keys=["level", "ranks"],
        columns={
            "level": _col("level"), "dofs": _col("dofs"), "ranks": _col("ranks"),
            "wall s": _col("wall_s"), "steps": _col("steps"),
            "Newton": _col("newton_iterations"), "factor": _col("factorizations"),
            "p_c/p_ci": _col("p_c_over_pci"), "t_fact s": _col("factor_s"),
            "step/fact": _col("step_over_factor"),
            "(its+1)": _col("newton_per_step_plus_one"),
        },
        fixed={"slenderness": 100.0},  # "R/h = 100"
    ),
]

#: the level-5 history table: only its "(now)" row is checked (by its own test below)
HISTORY_HEADER = "| code | wall s | factorisations | step/fact |"

#: header lines of the doc's tables left wholly unchecked on purpose (none at present;
#: what is left unchecked of the history table is said in the docstring)
UNCHECKED: list[str] = []


def _find(table: Table) -> tuple[int, list[str]]:
    for start, body in _fenced_blocks():
        if body and " ".join(body[0].split()) == table.header_line:
            return start, body
    pytest.fail(f"{DOC}: no fenced table with the header {table.header_line!r} (the "
                f"{table.name} table of {', '.join(table.files)})")


def test_every_table_of_the_doc_is_known():
    known = {t.header_line for t in TABLES}
    for start, body in _fenced_blocks():
        head = " ".join(body[0].split()) if body else ""
        assert head in known, (f"{DOC}:{start}: fenced block {head!r} is neither checked "
                               f"in tests/test_doc_tables.py nor listed as unchecked")
    for start, rows in _pipe_tables():
        assert rows[0].strip() in UNCHECKED + [HISTORY_HEADER], (
            f"{DOC}:{start}: table {rows[0]!r} is neither checked in "
            f"tests/test_doc_tables.py nor listed as unchecked")


@pytest.mark.parametrize("table", TABLES, ids=lambda t: t.name)
def test_table_is_the_files(table: Table):
    start, body = _find(table)
    rows = [(f, r) for f in table.files for r in _rows(f)]
    where = ", ".join(f"{RESULTS}/{f}" for f in table.files)
    bad, n_rows = [], 0
    for n, line in enumerate(body[1:], start=start + 1):
        cells = line.split()
        if not cells:
            continue
        numeric = [re.fullmatch(r"-?\d+(\.\d+)?", c) is not None or h in table.text
                   for c, h in zip(cells, table.header, strict=False)]
        if len(cells) != len(table.header) or not all(numeric):
            why = table.extra(line, rows) if table.extra else "not a table row"
            if why:
                bad.append(f"{DOC}:{n}: {line.strip()!r}: {why} ({where})")
            continue
        n_rows += 1
        cell = dict(zip(table.header, cells, strict=True))
        match = [(f, r) for f, r in rows
                 if all(_same(cell[k], table.columns[k](r))[0] for k in table.keys)]
        if len(match) != 1:
            keys = ", ".join(f"{k} = {cell[k]}" for k in table.keys)
            bad.append(f"{DOC}:{n}: {'no' if not match else 'more than one'} row with "
                       f"{keys} in {where}")
            continue
        f, r = match[0]
        for k, v in table.fixed.items():
            if r.get(k) != v:
                bad.append(f"{DOC}:{n}: {RESULTS}/{f}: the row has {k} = {r.get(k)!r}, the "
                           f"doc's text says {v!r}")
        for name, get in table.columns.items():
            ok, want = _same(cell[name], get(r))
            if not ok:
                bad.append(f"{DOC}:{n}: column {name!r}: doc {cell[name]}, "
                           f"{RESULTS}/{f} gives {want}")
    assert n_rows, f"{DOC}:{start}: the {table.name} table has no rows"
    assert not bad, "\n".join(bad)


def test_continuation_history_now_row_is_the_file():
    """The "(now)" row of the level-5 history table: its first run is continuation.json."""
    tables = [(s, rows) for s, rows in _pipe_tables() if rows[0].strip() == HISTORY_HEADER]
    assert len(tables) == 1, f"{DOC}: no single table {HISTORY_HEADER!r}"
    start, rows = tables[0]
    now = [(n, _cells(line)) for n, line in enumerate(rows, start=start)
           if "(now)" in line]
    assert len(now) == 1, f"{DOC}:{start}: the history table has no single '(now)' row"
    n, (_, wall, facts, per) = now[0]
    (r,) = [r for r in _rows("continuation.json") if r["level"] == 5 and r["ranks"] == 2]
    bad = []
    for name, cell, value in (("wall s", wall.split(",")[0], r["wall_s"]),
                              ("factorisations", facts, r["factorizations"]),
                              ("step/fact", per.split(",")[0], r["step_over_factor"])):
        ok, want = _same(cell.strip(), value)
        if not ok:
            bad.append(f"{DOC}:{n}: column {name!r}: doc {cell.strip()}, "
                       f"{RESULTS}/continuation.json gives {want}")
    assert not bad, "\n".join(bad)

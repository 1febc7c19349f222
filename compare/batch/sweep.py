"""``slam-xcheck compare --batch``: native vs GTSAM over many datasets.

The source is a folder (its ``*.npz``), a glob (``'runs/*/data.npz'``) or a sweep spec, a
TOML file that `native.simulate` expands into datasets, parameters × seeds::

    seeds = [0, 1, 2, 3]          # every combination below, once per seed
    [base]                        # SimulationConfig fields shared by all
    model = "linear"
    n_poses = 40
    [grid]                        # SimulationConfig fields -> the values to sweep
    n_landmarks = [8, 16]
    sigma_odom = [[[1e-4, 0], [0, 1e-4]], [[1e-3, 0], [0, 1e-3]]]

Each dataset is one task (`compare_item`: `compare.compare_dataset` and the report of
``slam-xcheck compare --report``); the summary table has the dataset, its parameters,
the verdict, the worst shape, offset and relative cost difference over the native × GTSAM
cells, and the seconds.
"""

from __future__ import annotations

import dataclasses
import glob
import itertools
import json
import math
import os
import tempfile
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from native.simulate import SimulationConfig

from ..cli.output import with_schema
from .engine import EngineConfig, TaskOutcome
from .errors import BatchError
from .gradebook import to_csv
from .keys import content_key, tool_fingerprint
from .progress import run_with_progress
from .result import BatchResult
from .store import ResultStore, write_atomic

COLUMNS = (
    "dataset",
    "parameters",
    "model",
    "verdict",
    "worst_shape",
    "worst_offset",
    "worst_cost_rel",
    "seconds",
    "error",
    "report",
)
"""Columns of ``summary.csv`` (positions in metres; ``parameters`` as JSON)."""

_FIELDS = {f.name for f in dataclasses.fields(SimulationConfig)}


@dataclass(frozen=True)
class CompareOptions:
    """The options of ``slam-xcheck compare`` a batch item runs with."""

    model: str | None = None
    """``--model`` for dataset files (None: per file)."""
    drop_unobserved: bool = False
    """``--drop-unobserved`` for dataset files."""
    methods: tuple[str, ...] | None = None
    """Native solvers (None: every installed one)."""
    configs: tuple[Any, ...] | None = None
    """GTSAM configurations (`slam_gtsam.GtsamConfig`; None: the default)."""
    all_gtsam: bool = False
    """Every GTSAM configuration of the dataset's model."""
    tol: Any = None
    """`compare.Tolerances` (None: the defaults)."""
    fault: str | None = None
    """``--inject`` fault name."""
    reference: str | None = None
    """``--reference`` label."""
    prior: str = "unit"
    """``--prior``."""
    marginal_variables: int | None = None
    """``--marginals`` (None: skip)."""

    def key_options(self) -> dict[str, Any]:
        """The options as plain JSON for `content_key`."""
        return json.loads(json.dumps(dataclasses.asdict(self), default=repr))


@dataclass(frozen=True)
class SweepItem:
    """One dataset of a batch: a file's bytes, or a simulation to run."""

    name: str
    """Unique name (the file stem, or ``sweep-007``)."""
    parameters: Mapping[str, Any]
    """What distinguishes it (the swept fields and the seed; the path for a file)."""
    data: bytes | None = None
    """The ``.npz`` bytes of a dataset file."""
    simulation: SimulationConfig | None = None
    """The config to simulate (a sweep spec's item)."""


def expand_source(source: str) -> list[SweepItem]:
    """The items of a folder, a glob or a ``.toml`` sweep spec.

    Raises
    ------
    BatchError
        Nothing matches, names collide, or the spec is invalid.
    """
    path = Path(source)
    if path.suffix == ".toml":
        return expand_sweep(path)
    if path.is_dir():
        files = sorted(path.glob("*.npz"))
        if not files:
            raise BatchError(f"--batch {source}: no .npz files in the folder")
    else:
        files = sorted(Path(p) for p in glob.glob(source))
        if not files:
            raise BatchError(f"--batch {source}: no file matches")
    items: list[SweepItem] = []
    seen: dict[str, Path] = {}
    for f in files:
        name = f.stem
        if name in seen:
            name = f"{f.parent.name}-{f.stem}"
        if name in seen:
            raise BatchError(f"--batch {source}: {f} and {seen[name]} have the same name")
        seen[name] = f
        try:
            data = f.read_bytes()
        except OSError as exc:
            raise BatchError(f"--batch {source}: cannot read {f}: {exc.strerror}") from None
        items.append(SweepItem(name, {"path": str(f)}, data=data))
    return items


def expand_sweep(path: Path) -> list[SweepItem]:
    """The datasets of a sweep spec: every ``[grid]`` combination × every seed.

    Raises
    ------
    BatchError
        Unreadable TOML, unknown field, empty grid value list, an invalid config.
    """
    try:
        spec = tomllib.loads(path.read_text())
    except OSError as exc:
        raise BatchError(f"--batch {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise BatchError(f"--batch {path}: not valid TOML: {exc}") from None
    unknown_keys = sorted(set(spec) - {"seeds", "base", "grid"})
    if unknown_keys:
        raise BatchError(
            f"--batch {path}: unknown key(s) {', '.join(unknown_keys)}; "
            "expected seeds, [base], [grid]"
        )
    base, grid = dict(spec.get("base", {})), dict(spec.get("grid", {}))
    seeds = spec.get("seeds", [base.pop("seed", 0)])
    for table, fields in (("base", base), ("grid", grid)):
        bad = sorted(set(fields) - _FIELDS)
        if bad:
            raise BatchError(
                f"--batch {path}: [{table}] has unknown field(s) {', '.join(bad)}; "
                f"SimulationConfig has {', '.join(sorted(_FIELDS))}"
            )
    for field, values in grid.items():
        if not isinstance(values, list) or not values:
            raise BatchError(f"--batch {path}: [grid] {field} must be a non-empty list")
    if not isinstance(seeds, list) or not seeds:
        raise BatchError(f"--batch {path}: seeds must be a non-empty list of integers")
    items = []
    names = list(grid)
    for k, (values, seed) in enumerate(itertools.product(itertools.product(*grid.values()), seeds)):
        parameters = {**dict(zip(names, values, strict=True)), "seed": seed}
        name = f"sweep-{k:03d}"
        try:
            config = SimulationConfig(**{**base, **parameters, "name": name})
        except (TypeError, ValueError) as exc:
            raise BatchError(f"--batch {path}: {name} {parameters}: {exc}") from None
        items.append(SweepItem(name, parameters, simulation=config))
    return items


def compare_item(options: CompareOptions, item: SweepItem) -> dict[str, Any]:
    """Compare one dataset (runs on a worker): its summary row and report files."""
    import slam_gtsam
    from compare import compare_dataset
    from compare.report import write_report
    from native.schema.dataset import DatasetError, load
    from native.simulate import simulate

    with tempfile.TemporaryDirectory(prefix="slam-xcheck-sweep-") as tmp:
        try:
            if item.simulation is not None:
                dataset = simulate(item.simulation)
            else:
                assert item.data is not None
                path = Path(tmp) / f"{item.name}.npz"
                path.write_bytes(item.data)
                dataset = load(path, options.model, drop_unobserved=options.drop_unobserved)
        except (DatasetError, ValueError) as exc:
            message = str(exc).replace(tmp + "/", "")
            return {"row": _row(item, error=message), "files": {"report.md": message.encode()}}
        configs = options.configs
        if options.all_gtsam:
            configs = slam_gtsam.configurations(dataset.model)
        try:
            comparison = compare_dataset(
                dataset,
                methods=options.methods,
                configs=configs,
                tol=options.tol,
                fault=options.fault,
                reference=options.reference,
                prior=options.prior,  # type: ignore[arg-type]
                marginal_variables=options.marginal_variables,
            )
        except (slam_gtsam.GtsamError, ValueError) as exc:
            message = " ".join(str(exc).split())
            return {"row": _row(item, error=message), "files": {"report.md": message.encode()}}
        report = Path(tmp) / "report"
        write_report([comparison], report, tol=options.tol)
        files = {
            p.relative_to(report).as_posix(): p.read_bytes()
            for p in sorted(report.rglob("*"))
            if p.is_file()
        }
        document = with_schema("comparison", comparison.to_json_dict())
        files["comparison.json"] = (json.dumps(_finite(document), indent=1) + "\n").encode()
        cells = comparison.matrix.cells or comparison.matrix.versus_reference
        row = _row(
            item,
            model=dataset.model,
            verdict="agree" if comparison.matrix.passed else "disagree",
            worst_shape=max(
                (max(a.pose_shape.max_abs, a.landmark_shape.max_abs) for a in cells),
                default=None,
            ),
            worst_offset=max((math.hypot(*a.offset) for a in cells), default=None),
            worst_cost_rel=max(
                (abs(a.cost_a - a.cost_b) / max(abs(a.cost_b), 1e-300) for a in cells),
                default=None,
            ),
            seconds=comparison.seconds,
        )
        return {"row": row, "files": files}


def _row(item: SweepItem, **fields: Any) -> dict[str, Any]:
    row: dict[str, Any] = {c: None for c in COLUMNS}
    row |= {"dataset": item.name, "parameters": dict(item.parameters), "verdict": "error"}
    row |= {"report": f"reports/{item.name}/report.md"}
    row |= fields
    return _finite(row)


def _finite(value: Any) -> Any:
    """``value`` through JSON with NaN and infinities as None (strict JSON)."""
    return json.loads(json.dumps(value), parse_constant=lambda name: None)


class SweepResult(BatchResult):
    """What `compare_batch` did (rows with the `COLUMNS` fields)."""

    def summary(self) -> str:
        """One line: counts, and how many were skipped."""
        bad = sum(r["verdict"] != "agree" for r in self.rows)
        verdict = "everything agrees" if bad == 0 else f"{bad} disagree or failed"
        return f"{len(self.rows)} dataset(s): {verdict} {self.reuse_line('compared')}"


def compare_batch(
    source: str,
    options: CompareOptions,
    out: Path,
    *,
    engine: EngineConfig | None = None,
    force: bool = False,
    quiet: bool = False,
    say: Callable[[str], None] | None = None,
) -> SweepResult:
    """Compare every dataset of ``source`` and write ``summary.csv``, ``summary.json``,
    ``report.md`` and ``reports/NAME/`` into ``out``.

    Raises
    ------
    BatchError
        Bad input (see `expand_source`, `ResultStore`, `run_tasks`).
    """
    engine = EngineConfig() if engine is None else engine
    say = say or (lambda message: None)
    items = expand_source(source)
    store = ResultStore(out, "compare", os.path.abspath(source), force=force, items="reports")
    options_json = options.key_options()
    rows: dict[str, dict[str, Any]] = {}
    keys: dict[str, str] = {}
    todo: dict[str, tuple[SweepItem]] = {}
    for item in items:
        files = {"data.npz": item.data} if item.data is not None else {}
        simulation = (
            {} if item.simulation is None else {"simulation": dataclasses.asdict(item.simulation)}
        )
        keys[item.name] = content_key(files, [], {**options_json, **simulation})
        committed = store.lookup(item.name, keys[item.name])
        if committed is not None:
            rows[item.name] = committed
        else:
            todo[item.name] = (item,)
    skipped = len(items) - len(todo)
    if skipped:
        say(f"{skipped} dataset(s) unchanged since their committed result: skipped")
    stats = None
    if todo:

        def handle(outcome: TaskOutcome) -> bool:
            value = outcome.value
            if outcome.error is not None or not isinstance(value, dict):
                (item,) = todo[outcome.name]
                row = {**_row(item, error=outcome.error), "report": None}
            else:
                row = value["row"]
                store.commit(outcome.name, keys[outcome.name], row, value["files"])
            rows[outcome.name] = row
            return row["verdict"] != "agree"

        stats = run_with_progress(
            compare_item,
            todo,
            engine,
            shared=(options,),
            label="comparing",
            noun="dataset(s)",
            quiet=quiet,
            say=say,
            handle=handle,
        )
    ordered = tuple(rows[item.name] for item in items)
    summary = {
        "kind": "compare",
        "source": source,
        "engine": engine.describe(),
        "tool": tool_fingerprint(),
        "skipped_unchanged": skipped,
        "compared": len(todo),
    }
    paths = _write_summary(out, ordered, summary)
    return SweepResult(ordered, skipped, len(todo), tuple(paths), stats, good="agree")


def _write_summary(
    root: Path, rows: Sequence[Mapping[str, Any]], summary: Mapping[str, Any]
) -> list[Path]:
    paths = [root / "summary.csv", root / "summary.json", root / "report.md"]
    table = [{**r, "parameters": json.dumps(r["parameters"], sort_keys=True)} for r in rows]
    write_atomic(paths[0], to_csv(table, COLUMNS))
    document = with_schema(
        "compare_batch", {**summary, "columns": list(COLUMNS), "rows": list(rows)}
    )
    write_atomic(paths[1], json.dumps(document, indent=2, allow_nan=False) + "\n")
    write_atomic(paths[2], summary_markdown(rows, summary))
    return paths


def _fmt(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.2e}"
    return str(value)


def summary_markdown(rows: Sequence[Mapping[str, Any]], summary: Mapping[str, Any]) -> str:
    """``report.md`` of a dataset batch: disagreements and errors first, then the rest."""
    order = {"error": 0, "disagree": 1, "agree": 2}
    ranked = sorted(rows, key=lambda r: (order.get(r["verdict"], 0), r["dataset"]))
    bad = sum(r["verdict"] != "agree" for r in rows)
    out = ["# Dataset batch", "", f"**{len(rows)} dataset(s), {bad} disagree or failed**", ""]
    out += [f"- source: `{summary['source']}`", f"- engine: {summary['engine']}", ""]
    headers: tuple[str, ...] = ("dataset", "parameters", "model", "verdict", "worst shape [m]")
    headers += ("worst offset [m]", "worst cost (rel.)", "seconds", "error")
    out += ["| " + " | ".join(headers) + " |", "|" + " --- |" * len(headers)]
    for r in ranked:
        name = f"[{r['dataset']}]({r['report']})" if r.get("report") else r["dataset"]
        params = ", ".join(f"{k}={v}" for k, v in r["parameters"].items())
        verdict = r["verdict"] if r["verdict"] == "agree" else r["verdict"].upper()
        cells = [name, params, _fmt(r["model"]), verdict]
        cells += [_fmt(r[c]) for c in ("worst_shape", "worst_offset", "worst_cost_rel")]
        cells += [f"{r['seconds']:.2f}" if r["seconds"] is not None else "", _fmt(r["error"])]
        out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    out.append("")
    return "\n".join(out)

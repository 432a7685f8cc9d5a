"""A sweep's spec file: tasks × methods × seeds × budgets × a hyperparameter grid, read from YAML.

The file names the flags of the ordinary commands (``rrlfd collect``, ``train-bc``, ``train-residual``), so a
cell of the grid is a command a user could type.
``sweeps/tiny.yaml`` is the smallest example, with every key explained.

Every method runs on the BC base of the same task and seed; ``bc`` itself is always a method of the grid.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from rrlfd.errors import ConfigError
from rrlfd.eval.protocol import DEFAULT_EVAL_EPISODES

_TOP_KEYS = {
    "name",
    "tasks",
    "seeds",
    "eval_episodes",
    "collect",
    "demos_per_seed",
    "bc",
    "bc_grid",
    "methods",
    "per_task",
}
DEMO_SEED_STRIDE = 100_000
"""Seed s's demos start at reset seed s · 100 000 (the quickstart's; far from the held-out 5000 on)."""
_METHOD_KEYS = {"method", "preset", "budgets", "options", "grid", "bases"}
_BASE_PARTS = {"default": slice(0, 1), "all": slice(None), "grid": slice(1, None)}
"""A method's ``bases``: which of a seed's bases (the default, then the ``bc_grid``'s points) it runs on."""
_BASES = tuple(_BASE_PARTS)
BASE_FLAG_PREFIX = "bc."
"""A BC grid's flags are ``train-bc``'s nested ones, so a row's options say which base it ran on."""
_PER_TASK_KEYS = {"collect", "data", "bc", "ingest", "bc_grid", "bases"}
INGESTERS = ("hand-dapg", "minari")
"""The ``rrlfd ingest`` commands a task's demos may come from."""


def _set(common: Mapping[str, Any], task: Mapping[str, Any]) -> dict[str, Any]:
    """The common flags with a task's on top; a task's ``None`` (YAML ``null``) removes the flag."""
    return {key: value for key, value in {**common, **task}.items() if value is not None}


@dataclass(frozen=True)
class MethodSpec:
    """One method of the grid and its variants.

    Args:
        name: its name in the results (``residual``, ``residual-td3``).
        method: what it runs (``residual``; ``rrlfd.experiments.cells`` knows each one's command).
        budgets: RL frame counts it is evaluated at (it trains to the largest).
        preset: the command's ``--preset``.
        options: flags of the command for every variant (``{residual.visible-state: full}``).
        grid: flag -> values; every combination is a variant (the paper's c × σ grid).
        bases: ``default`` runs it on the task and seed's default BC base; ``all`` also on every point of
            the spec's ``bc_grid`` (bases of several strengths), the base's flags among its options;
            ``grid`` on the grid's points alone (a comparison on a weaker base than the default).
    """

    name: str
    method: str
    budgets: tuple[int, ...]
    preset: str | None = None
    options: Mapping[str, Any] = field(default_factory=dict)
    grid: Mapping[str, tuple[Any, ...]] = field(default_factory=dict)
    bases: str = "default"

    def variants(self) -> list[dict[str, Any]]:
        """Every grid point (``[{}]`` without a grid), in the order the file lists the values."""
        return grid_points(self.grid)


def _capped(method: MethodSpec, max_frames: int) -> MethodSpec:
    budgets = tuple(b for b in method.budgets if b <= max_frames)
    if not budgets:
        raise ConfigError(
            f"--max-frames {max_frames} is below every budget of {method.name!r} "
            f"({', '.join(map(str, method.budgets))}); give at least {min(method.budgets)}."
        )
    return dataclasses.replace(method, budgets=budgets)


def grid_points(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every combination of a grid's values (``[{}]`` for no grid), in the order the file lists them."""
    keys = list(grid)
    return [dict(zip(keys, values, strict=True)) for values in itertools.product(*grid.values())]


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep runs.

    Args:
        tasks: task names (``rrlfd envs``).
        seeds: seeds; each (task, seed) trains its own BC base and every method on it.
        methods: the RL methods beside BC.
        eval_episodes: held-out episodes of every evaluation (the protocol's seeds).
        collect: ``rrlfd collect`` flags of every task's demos (one dataset per task).
        demos_per_seed: a dataset per task and seed instead, the seed's demos from reset seed
            ``DEMO_SEED_STRIDE · seed`` on (as ``rrlfd quickstart --seed`` records them).
        bc: ``rrlfd train-bc`` flags (``preset`` among them).
        per_task: task -> ``collect`` / ``bc`` flags that add to the common ones, ``data: FILE.h5`` (an
            existing dataset instead of collecting one), or ``ingest: {ingester: hand-dapg, source: FILE,
            ...flags}`` (``rrlfd ingest`` makes the dataset once, for every seed: the paper's human demos),
            or a ``bc_grid`` of its own in place of the common one.
        bc_grid: ``train-bc`` flags (``bc.*``) -> values: beside the default base, one BC base per
            combination on the same demos (BC against the number of demos, bases of several strengths).
        name: the spec's name (default: the file's stem).
        every_base: plan every BC base; ``False`` (``only`` some methods, not ``bc``): only the bases
            those methods run on.
    """

    tasks: tuple[str, ...]
    seeds: tuple[int, ...]
    methods: tuple[MethodSpec, ...]
    eval_episodes: int = DEFAULT_EVAL_EPISODES
    collect: Mapping[str, Any] = field(default_factory=dict)
    demos_per_seed: bool = False
    bc: Mapping[str, Any] = field(default_factory=dict)
    per_task: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    bc_grid: Mapping[str, tuple[Any, ...]] = field(default_factory=dict)
    name: str = "sweep"
    every_base: bool = True

    def bc_variants(self, task: str) -> list[dict[str, Any]]:
        """The BC bases of each seed of ``task``: the default (``{}``), then each point of its ``bc_grid``."""
        grid = self.per_task.get(task, {}).get("bc_grid", self.bc_grid)
        return [{}, *grid_points(grid)] if grid else [{}]

    def bases_of(self, task: str, method: MethodSpec) -> str:
        """Which bases ``method`` runs on for ``task``: the task's ``bases`` if it sets one, else its own."""
        return str(self.per_task.get(task, {}).get("bases", method.bases))

    def on_bases(self, task: str, method: MethodSpec) -> slice:
        """The part of a seed's bases (the default, then the ``bc_grid``'s points) ``method`` runs on."""
        return _BASE_PARTS[self.bases_of(task, method)]

    def planned_bases(self, task: str) -> list[int]:
        """Which of a seed's bases (``bc_variants``' indices) the sweep trains: all, or the methods' own."""
        every = range(len(self.bc_variants(task)))
        if self.every_base:
            return list(every)
        return sorted({i for method in self.methods for i in every[self.on_bases(task, method)]})

    def collect_flags(self, task: str, seed: int | None = None) -> dict[str, Any]:
        """The ``rrlfd collect`` flags of ``task``'s demos (of ``seed``'s, with ``demos_per_seed``).

        A task's ``null`` removes a flag of the common ones (a UR5 camera on an Adroit task).
        """
        flags = _set(self.collect, self.per_task.get(task, {}).get("collect", {}))
        return flags if seed is None else {**flags, "seed": DEMO_SEED_STRIDE * seed}

    def bc_flags(self, task: str) -> dict[str, Any]:
        """The ``rrlfd train-bc`` flags of ``task``'s bases (the demos' image size unless given)."""
        flags = _set(self.bc, self.per_task.get(task, {}).get("bc", {}))
        ingest = self.ingest_flags(task)
        size = (ingest[2] if ingest else self.collect_flags(task)).get("image-size")
        if size is not None and not {"image-size", "bc.image-size"} & set(flags):
            flags["bc.image-size"] = size
        return flags

    def only(
        self,
        tasks: tuple[str, ...] = (),
        seeds: tuple[int, ...] = (),
        methods: tuple[str, ...] = (),
        max_frames: int = 0,
    ) -> SweepSpec:
        """The spec with only the given ``tasks``, ``seeds`` and ``methods`` (all where empty), in its order.

        ``max_frames`` (0: no cap) keeps each method's budgets at or below it; a cell run so far resumes its
        run directory when the whole spec runs later.

        Raises:
            ConfigError: a task, seed or method the spec does not list, or a cap below a method's budgets.
        """
        names = ("bc", *(method.name for method in self.methods))  # `bc`: the bases alone
        for kind, wanted, have in (
            ("task", tasks, self.tasks),
            ("seed", seeds, self.seeds),
            ("method", methods, names),
        ):
            unknown = [value for value in wanted if value not in have]
            if unknown:
                raise ConfigError(
                    f"the spec {self.name!r} has no {kind} {unknown[0]!r}; its {kind}s are: "
                    f"{', '.join(map(str, have)) or '(none)'}."
                )
        keep = tuple(task for task in self.tasks if task in tasks) if tasks else self.tasks
        per_task = {task: entry for task, entry in self.per_task.items() if task in keep}
        kept_seeds = tuple(seed for seed in self.seeds if seed in seeds) if seeds else self.seeds
        kept = [m for m in self.methods if m.name in methods] if methods else list(self.methods)
        if max_frames:
            kept = [_capped(method, max_frames) for method in kept]
        every_base = self.every_base and (not methods or "bc" in methods)
        return dataclasses.replace(
            self, tasks=keep, seeds=kept_seeds, methods=tuple(kept), per_task=per_task, every_base=every_base
        )

    def ingest_flags(self, task: str) -> tuple[str, str, dict[str, Any]] | None:
        """(ingester, source, its other flags) of a task whose demos ``rrlfd ingest`` makes, else ``None``."""
        entry = self.per_task.get(task, {}).get("ingest")
        if entry is None:
            return None
        flags = {k: v for k, v in entry.items() if k not in ("ingester", "source")}
        return str(entry["ingester"]), str(entry["source"]), flags

    def dataset(self, task: str) -> Path | None:
        """The existing dataset a task names instead of collecting one."""
        data = self.per_task.get(task, {}).get("data")
        return None if data is None else Path(data)

    @classmethod
    def from_file(cls, path: Path) -> SweepSpec:
        """Read and check a YAML spec.

        Raises:
            ConfigError: the file is missing, not YAML, or names an unknown key, task or method.
        """
        if not path.is_file():
            raise ConfigError(f"{path} does not exist; pass a sweep spec such as sweeps/tiny.yaml.")
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as err:
            raise ConfigError(f"{path} is not valid YAML ({err}).") from err
        return cls.from_dict(data, source=path)

    @classmethod
    def from_dict(cls, data: Any, source: Path | str = "<spec>") -> SweepSpec:
        """Build and check a spec from its parsed YAML."""
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: a sweep spec is a mapping with `tasks`, `seeds` and `methods`.")
        _known(data, _TOP_KEYS, source, "the spec")
        tasks = _nonempty_list(data, "tasks", source)
        _check_tasks(tasks, source)
        seeds = tuple(int(s) for s in _nonempty_list(data, "seeds", source))
        methods = data.get("methods") or {}
        if not isinstance(methods, dict) or "bc" in methods:
            raise ConfigError(
                f"{source}: `methods` maps names to methods (`bc` always runs; do not list it)."
            )
        per_task = data.get("per_task") or {}
        for task, entry in per_task.items():
            if task not in tasks:
                raise ConfigError(f"{source}: `per_task` names {task!r}, which is not in `tasks`.")
            _known(entry, _PER_TASK_KEYS, source, f"per_task.{task}")
            _check_ingest(entry.get("ingest"), source, task)
        per_task = {task: dict(entry) for task, entry in per_task.items()}
        for task, entry in per_task.items():
            if "bc_grid" in entry:
                entry["bc_grid"] = _base_grid(entry["bc_grid"] or {}, source, f"per_task.{task}.bc_grid")
        bc_grid = _base_grid(data.get("bc_grid") or {}, source, "bc_grid")
        episodes = int(data.get("eval_episodes", DEFAULT_EVAL_EPISODES))
        if episodes < 1:
            raise ConfigError(f"{source}: `eval_episodes` must be at least 1; got {episodes}.")
        spec = cls(
            tasks=tuple(tasks),
            seeds=seeds,
            methods=tuple(_method(name, entry, source) for name, entry in methods.items()),
            eval_episodes=episodes,
            collect=dict(data.get("collect") or {}),
            demos_per_seed=bool(data.get("demos_per_seed", False)),
            bc=dict(data.get("bc") or {}),
            per_task=per_task,
            bc_grid=bc_grid,
            name=str(data.get("name") or Path(str(source)).stem),
        )
        _check_bases(spec, source)
        return spec


def select(
    specs: Sequence[SweepSpec],
    tasks: tuple[str, ...] = (),
    seeds: tuple[int, ...] = (),
    methods: tuple[str, ...] = (),
    max_frames: int = 0,
) -> list[SweepSpec]:
    """Part of several specs that share a directory: each keeps what it has of the given values.

    One spec is :meth:`SweepSpec.only`, strict. Of several, a spec that has none of the ``tasks``, ``seeds``
    or ``methods`` asked for drops out; a value that no spec has is an error.

    Raises:
        ConfigError: a task, seed or method none of the specs lists, or a cap below a method's budgets.
    """
    if len(specs) == 1:
        return [specs[0].only(tasks, seeds, methods, max_frames)]
    asked = (tasks, seeds, methods)
    have = [(spec.tasks, spec.seeds, ("bc", *(method.name for method in spec.methods))) for spec in specs]
    for index, (kind, wanted) in enumerate(zip(("task", "seed", "method"), asked, strict=True)):
        unknown = [value for value in wanted if not any(value in owned[index] for owned in have)]
        if unknown:
            names = ", ".join(repr(spec.name) for spec in specs)
            raise ConfigError(f"none of the specs {names} has the {kind} {unknown[0]!r}.")
    kept = []
    for spec, owned in zip(specs, have, strict=True):
        parts = [tuple(v for v in wanted if v in own) for wanted, own in zip(asked, owned, strict=True)]
        if all(part or not wanted for part, wanted in zip(parts, asked, strict=True)):
            kept.append(spec.only(*parts, max_frames))
    return kept


def _known(entry: Any, allowed: set[str], source: Path | str, where: str) -> None:
    if not isinstance(entry, dict):
        raise ConfigError(f"{source}: {where} must be a mapping; got {entry!r}.")
    unknown = sorted(set(entry) - allowed)
    if unknown:
        raise ConfigError(
            f"{source}: {where} has unknown keys {unknown}; the keys are: {', '.join(sorted(allowed))}."
        )


def _nonempty_list(data: Mapping[str, Any], key: str, source: Path | str) -> list[Any]:
    value = data.get(key)
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{source}: `{key}` must be a non-empty list; got {value!r}.")
    if len(set(map(str, value))) != len(value):
        raise ConfigError(f"{source}: `{key}` lists a value twice: {value}.")
    return value


def _check_tasks(tasks: list[Any], source: Path | str) -> None:
    from rrlfd.envs import get_task

    for task in tasks:
        try:
            get_task(str(task))
        except ConfigError as err:
            raise ConfigError(f"{source}: {err}") from err


def _method(name: str, entry: Any, source: Path | str) -> MethodSpec:
    _known(entry, _METHOD_KEYS, source, f"methods.{name}")
    method = str(entry.get("method", name))
    budgets = entry.get("budgets")
    if not isinstance(budgets, list) or not budgets or any(not isinstance(b, int) or b < 1 for b in budgets):
        raise ConfigError(f"{source}: methods.{name}: `budgets` must be a list of positive frame counts.")
    grid = _grid(entry.get("grid") or {}, source, f"methods.{name}.grid")
    bases = _bases_value(entry, source, f"methods.{name}")
    return MethodSpec(
        name=name,
        method=method,
        budgets=tuple(sorted(budgets)),
        preset=entry.get("preset"),
        options=dict(entry.get("options") or {}),
        grid=grid,
        bases=bases,
    )


def _bases_value(entry: Mapping[str, Any], source: Path | str, where: str) -> str:
    bases = str(entry.get("bases", "default"))
    if bases not in _BASES:
        raise ConfigError(f"{source}: {where}.bases must be `default`, `all` or `grid`; got {bases!r}.")
    return bases


def _check_bases(spec: SweepSpec, source: Path | str) -> None:
    """Each task's ``bases`` is a known value, and a method on the grid's bases alone has a grid there."""
    for task, entry in spec.per_task.items():
        _bases_value(entry, source, f"per_task.{task}")
    for task in spec.tasks:
        for method in spec.methods:
            if spec.bases_of(task, method) == "grid" and len(spec.bc_variants(task)) == 1:
                raise ConfigError(
                    f"{source}: methods.{method.name} runs on `bases: grid` but {task} has no bc_grid; "
                    "give it one (or per_task.TASK.bc_grid) or use `bases: default`."
                )


def _check_ingest(entry: Any, source: Path | str, task: str) -> None:
    if entry is None:
        return
    if not isinstance(entry, dict) or entry.get("ingester") not in INGESTERS or "source" not in entry:
        raise ConfigError(
            f"{source}: per_task.{task}.ingest needs `ingester` ({' or '.join(INGESTERS)}) and `source`; "
            f"got {entry!r}."
        )


def _base_grid(grid: Any, source: Path | str, where: str) -> dict[str, tuple[Any, ...]]:
    checked = _grid(grid, source, where)
    wrong = [key for key in checked if not key.startswith(BASE_FLAG_PREFIX)]
    if wrong:
        raise ConfigError(
            f"{source}: {where}.{wrong[0]}: a BC grid takes train-bc's `{BASE_FLAG_PREFIX}*` flags "
            f"(e.g. `bc.data.max-episodes`)."
        )
    return checked


def _grid(grid: Any, source: Path | str, where: str) -> dict[str, tuple[Any, ...]]:
    if not isinstance(grid, dict):
        raise ConfigError(f"{source}: {where} maps flags to lists of values; got {grid!r}.")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{source}: {where}.{key} must be a non-empty list of values.")
    return {key: tuple(values) for key, values in grid.items()}

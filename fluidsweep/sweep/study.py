"""The study file (DESIGN.md "Study file"): read, checked, and expanded into cases.

A study file is TOML data, never executed. It names a base scene, overrides applied to every case
(`[set]`), the lists whose cartesian product gives the cases (`[sweep]`), how cases run
(`[execution]`), the numbers' inputs (`[numbers]`) and the SLURM sizes (`[slurm]`). Named
`[variants]` (each a table of overrides, e.g. `dt-half = { "numerics.dt_safety" = 0.1 }`) multiply
the cases: every combination of the [sweep] lists runs once as the [set] alone (variant "base")
and once with each variant's overrides on top, its name in the tables' `variant` column, so one
study measures what each knob changes against the same base cases. The commands
that run cases (the MPI launcher, job set-up lines) are site settings (fluidsweep.sweep.site); a
study naming them is refused unless the user trusts it (`trust_commands`). Every case
is a fully resolved `Scene`; its identity is `Scene.hash()`, so a case's directory depends only on
the physics it runs, not on how the study spelled it.
"""

from __future__ import annotations

import itertools
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fluidsweep.errors import SceneError, StudyError
from fluidsweep.scene import Scene, builtin_scenes
from fluidsweep.schema import NUMBER, at_least, check_table, check_top_level, check_value, open_unit, positive
from fluidsweep.sweep.site import DEFAULT_PATH, SLURM, check_command, check_setup

# table -> key -> (type, default, check, doc), as the scene's (fluidsweep.schema)
OPTIONS: dict[str, dict[str, tuple]] = {
    "sweep": {
        "mode": (str, "grid", None, '"grid" (every combination) or "adaptive" (bisect the transition)'),
        "refine": (str, "liquid.surface_tension", None, "adaptive: the key bisected in log scale"),
        "metric": (str, "mixing_rate_per_s", None, "adaptive: the summary metric compared with dry"),
        "threshold": (NUMBER, 0.5, open_unit, "adaptive: cohesive when metric / metric_dry < this"),
        "tolerance": (NUMBER, 0.1, positive, "adaptive: stop when hi / lo - 1 <= this (Ca_g ratio)"),
        "max_refinements": (int, 12, at_least(1), "adaptive: most bisection cases per line"),
    },
    "execution": {
        "ranks_per_case": (int, 1, at_least(1), "MPI ranks per case; > 1 runs under mpiexec"),
        "retries": (int, 1, at_least(0), "reruns of a failed case"),
        "timeout_s": (NUMBER, None, positive, "wall-clock limit of one case attempt, s"),
    },
    "numbers": {
        "voidage": (NUMBER, 0.4, open_unit, "eps of the numbers (PHYSICS.md 9: dry eps_mf, else 0.4)"),
    },
    "slurm": SLURM,
}
TABLES = ("set", "variants", *OPTIONS)
BASE = "base"  # the variant of the [set] alone
COMMANDS = {"mpiexec": "execution", "setup": "slurm"}  # command keys a study may hold only if trusted
MODES = ("grid", "adaptive")


def _flatten(table: dict, where: str) -> dict[str, Any]:
    """Dotted keys: `"run.seed" = 1` and `run.seed = 1` (a nested TOML table) mean the same."""
    out = {}
    for key, value in table.items():
        if isinstance(value, dict):
            for sub, v in value.items():
                if isinstance(v, dict):
                    raise StudyError(f"{where}: {key}.{sub} is a table; write scene keys as table.key")
                out[f"{key}.{sub}"] = v
        else:
            out[key] = value
    return out


def _variants(table: dict) -> dict[str, dict[str, Any]]:
    """[variants]: name -> its overrides (dotted scene keys), each checked for its shape."""
    out = {}
    for name, overrides in table.items():
        if name == BASE:
            raise StudyError(f'[variants] {BASE}: the name "{BASE}" is the [set] alone; choose another')
        if not isinstance(overrides, dict) or not overrides:
            raise StudyError(
                f"[variants] {name} = {overrides!r}: give a table of scene overrides, e.g. "
                f'{name} = {{ "numerics.dt_safety" = 0.1 }}'
            )
        out[name] = _flatten(overrides, f"[variants] {name}")
    return out


def check_options(table: str, given: dict) -> dict[str, Any]:
    """The options of one table of the study file, checked, with defaults filled in."""
    hint = '; swept scene keys are written table.key, e.g. "run.seed"' if table == "sweep" else ""
    return check_table(table, given, OPTIONS[table], StudyError, hint)


def refuse_commands(commands: dict[str, Any]) -> StudyError:
    """The error for a study that names commands: where they go now, and the site file to write."""
    keys = " and ".join(f"[{COMMANDS[k]}] {k}" for k in commands)
    lines = "\n".join(f"  {k} = {tomlvalue(v)}" for k, v in commands.items())
    return StudyError(
        f"{keys}: a study file is data and cannot run commands. Commands are site settings: put "
        f"them in a site file (--site FILE, $FLUIDSWEEP_SITE, or {DEFAULT_PATH}), e.g.\n{lines}\n"
        "and remove them from the study; or, if you trust whoever wrote this study, pass "
        "--trust-study-commands to run them as they are"
    )


def tomlvalue(value) -> str:
    """A string or a list of strings as TOML (JSON's quoting is valid TOML for these)."""
    import json

    return json.dumps(value)


@dataclass(frozen=True)
class Case:
    """One case: the swept values that make it (`params`) and its resolved scene."""

    params: dict[str, Any]
    scene: Scene

    @property
    def case_id(self) -> str:
        return self.scene.hash()


@dataclass
class Study:
    """A checked study file. `cases()` expands it; `case(params)` builds one case of it.

    `commands` are the commands its cases and jobs run: `mpiexec` (None: the launcher matching
    mpi4py) and `setup` (job set-up lines). They come from the site file (`apply_site` in
    fluidsweep.sweep.cli), or from the study itself when it was read with trust_commands.
    `slurm_given` is the [slurm] table as written, before defaults.
    """

    name: str
    scene: str
    fixed: dict[str, Any]
    sweep: dict[str, list]
    options: dict[str, dict[str, Any]]
    source: str = ""
    commands: dict[str, Any] = field(default_factory=lambda: {"mpiexec": None, "setup": []})
    slurm_given: dict[str, Any] = field(default_factory=dict)
    variants: dict[str, dict[str, Any]] = field(default_factory=dict)

    @classmethod
    def from_toml(cls, path: str | Path, trust_commands: bool = False) -> Study:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise StudyError(f"study {str(path)!r}: no such file") from None
        except tomllib.TOMLDecodeError as exc:
            raise StudyError(f"{path}: not valid TOML: {exc}") from None
        try:
            return cls.from_dict(
                data, base_dir=path.parent, default_name=path.stem, source=str(path),
                trust_commands=trust_commands,
            )
        except SceneError as exc:
            raise StudyError(f"{path}: {exc}") from None

    @classmethod
    def from_dict(
        cls,
        data: dict,
        base_dir: str | Path = ".",
        default_name: str = "study",
        source: str = "",
        trust_commands: bool = False,
    ) -> Study:
        check_top_level(data, TABLES, ("name", "scene"), StudyError)
        data = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
        commands = {key: data.get(table, {}).pop(key) for key, table in COMMANDS.items()
                    if key in data.get(table, {})}
        if commands and not trust_commands:
            raise refuse_commands(commands)
        name = check_value("name", data.get("name", default_name), str, None, StudyError)
        if "scene" not in data:
            raise StudyError(
                'scene is required: add `scene = "thesis-bed"` (a built-in name, or a path relative '
                "to the study file) at the top"
            )
        scene = check_value("scene", data["scene"], str, None, StudyError)
        relative = Path(base_dir) / scene
        if relative.is_file():
            scene = str(relative.resolve())
        elif scene not in builtin_scenes():
            raise StudyError(
                f"scene = {scene!r}: no file {str(relative)!r} and no built-in scene of that name; "
                f"built-in scenes: {', '.join(builtin_scenes())}"
            )
        fixed = _flatten(data.get("set", {}), "[set]")
        raw_sweep = _flatten(data.get("sweep", {}), "[sweep]")
        sweep = {k: v for k, v in raw_sweep.items() if "." in k}
        options = {t: check_options(t, data.get(t, {}) if t != "sweep" else {}) for t in OPTIONS}
        options["sweep"] = check_options("sweep", {k: v for k, v in raw_sweep.items() if "." not in k})
        variants = _variants(data.get("variants", {}))
        study = cls(name, scene, fixed, sweep, options, source, slurm_given=dict(data.get("slurm", {})),
                    variants=variants)
        study._validate()
        if commands:
            study.commands = {
                "mpiexec": check_command("execution.mpiexec", commands.get("mpiexec")),
                "setup": check_setup("slurm.setup", commands.get("setup", [])),
            }
        return study

    def _validate(self) -> None:
        mode = self.options["sweep"]["mode"]
        if mode not in MODES:
            raise StudyError(f"sweep.mode = {mode!r}: must be one of {', '.join(map(repr, MODES))}")
        for key, values in self.sweep.items():
            where = f'[sweep] "{key}"'
            if not isinstance(values, list) or not values:
                raise StudyError(f"{where} = {values!r}: give a non-empty list of values, e.g. [0.1, 0.2]")
            if key in self.fixed:
                raise StudyError(f'"{key}" is in both [set] and [sweep]; keep it in one of them')
        try:
            Scene.from_toml(self.scene, self.fixed)
        except SceneError as exc:
            raise StudyError(f"[set]: {exc}") from None
        for key, values in self.sweep.items():
            for value in values:  # each value on its own, so the message names the one at fault
                try:
                    Scene.from_toml(self.scene, {**self.fixed, key: value})
                except SceneError as exc:
                    raise StudyError(f'[sweep] "{key}" value {value!r}: {exc}') from None
        for name, overrides in self.variants.items():
            try:
                Scene.from_toml(self.scene, {**self.fixed, **overrides})
            except SceneError as exc:
                raise StudyError(f"[variants] {name}: {exc}") from None
            for key in overrides:
                if key in self.sweep:
                    raise StudyError(
                        f'[variants] {name}: "{key}" is swept in [sweep]; a variant may set only keys '
                        "that [sweep] does not"
                    )
        if mode == "adaptive":
            self._validate_adaptive()
        self.cases()  # every combination resolves, and no two are the same scene

    def _validate_adaptive(self) -> None:
        refine = self.options["sweep"]["refine"]
        values = self.sweep.get(refine)
        if values is None:
            raise StudyError(
                f'sweep.mode = "adaptive" refines "{refine}": add `"{refine}" = [low, high]` to [sweep] '
                "(the starting values of the bisection), or name another key with sweep.refine"
            )
        if sum(1 for v in values if isinstance(v, NUMBER) and v > 0) < 2:
            raise StudyError(
                f'[sweep] "{refine}" = {values!r}: adaptive mode needs at least two positive values to '
                "bisect between (the dry case, 0, is added by itself)"
            )
        self.case({k: v[0] for k, v in self.sweep.items()} | {refine: 0.0})  # the dry case must resolve

    def case(self, params: dict[str, Any]) -> Case:
        """The case for swept values `params` (the [set] overrides beneath them, then the overrides
        of `params["variant"]` where the study has variants)."""
        params = dict(params)
        overrides = dict(self.fixed)
        if self.variants:
            params.setdefault("variant", BASE)
            overrides |= self.variants.get(params["variant"], {})
        swept = {k: v for k, v in params.items() if k != "variant"}
        try:
            return Case(params, Scene.from_toml(self.scene, {**overrides, **swept}))
        except SceneError as exc:
            shown = ", ".join(f"{k} = {v!r}" for k, v in params.items())
            raise StudyError(f"case {shown}: {exc}") from None

    def variant_names(self) -> list[str]:
        """"base" and the [variants] in file order; [] for a study without variants."""
        return [BASE, *self.variants] if self.variants else []

    def cases(self) -> list[Case]:
        """Every combination of the [sweep] lists (in file order), each a resolved case; with
        [variants], each combination once per variant (base first)."""
        keys = list(self.sweep)
        names = self.variant_names() or [None]
        cases, seen = [], {}
        for name, combo in itertools.product(names, itertools.product(*(self.sweep[k] for k in keys))):
            params = dict(zip(keys, combo, strict=True))
            case = self.case(params if name is None else {"variant": name, **params})
            if case.case_id in seen:
                raise StudyError(
                    f"cases {seen[case.case_id]} and {case.params} resolve to the same scene; "
                    "remove the duplicate value from [sweep] (or the variant that changes nothing)"
                )
            seen[case.case_id] = case.params
            cases.append(case)
        return cases

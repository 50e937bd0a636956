"""Sweep files: TOML -> validated ``Sweep`` -> one ``RunSpec`` per grid combination.

Format
------
::

    name = "demo"                 # required: [A-Za-z0-9][A-Za-z0-9._-]*, the results sub-directory
    description = "..."           # optional, free text

    [grid]                        # required, >= 1 axis; the cartesian product gives the runs
    alpha = [0.0, 0.001]          # keys are RunSpec flat names (engine.spec.flat_paths()):
    N = [256]                     #   protocol N alpha seed p_tol phi_initial phi_max phi_min dphi
    protocol = ["phi"]            #   stop_after_unjammed p_max dp p_min A pressure_tol relax_mode
    seed = [1, 2]                 #   relax_time relax_time_max relax_force_tol relax_ke_tol relax_fire_first
                                  #   G_method G_every G_gamma0 G_omega G_cycles vdos_phi vdos_branch
                                  #   vdos_bins gr_phi gr_branch gr_bins gr_r_max snapshot_phi
                                  #   snapshot_branch dt eta skin
    [defaults]                    # optional: any flat name -> one value shared by every run
    p_tol = 1e-7

    [phi]                         # protocol blocks: the RunSpec's nested sections, same key names
    phi_initial = 0.30            #   phi_initial phi_max phi_min dphi stop_after_unjammed
    # [pressure]                  #   p_max dp p_min A pressure_tol (pressure-protocol runs only)
    [relax]                       #   mode time time_max force_tol ke_tol fire_first  (flat: relax_mode, ...)
    mode = "converged"
    [measure]                     #   G = {method, every, gamma0, omega, cycles}   (flat: G_method, ...)
    G = { method = "linear_response", every = 1 }
    vdos = { phi = [0.60], branch = "compression", bins = 60 }   # also gr = {phi, branch, bins,
    [engine]                      #   r_max}, snapshot = {phi, branch};  dt eta skin
    dt = 0.05
    [checkpoint]                  # optional, not part of the run id: how often a run checkpoints
    every_states = 10             #   (states, default 10) or
    every_seconds = 60.0          #   (seconds of wall time, default 60), whichever comes first

Rules
-----
- A parameter is set in one place only: a grid axis, ``[defaults]``, or its block. Setting it in
  two is an error (the file would not say which wins).
- Every grid axis is a non-empty list without repeated values.
- Runs of the phi protocol never read the ``[pressure]`` block, and runs of the pressure protocol
  read only ``phi_initial`` of ``[phi]`` (their starting packing), so neither a grid axis nor a
  block value of those fields is applied to them (``UNREAD``): the run keeps the RunSpec default
  and its run id does not change when they do. Such a protocol field that no run of the sweep
  reads is an error (a ``[pressure]`` block in a sweep of phi runs only). (Fields that a run's
  other settings make moot, such as relax.time_max in the fixed mode, are applied as given.)
  Combinations that then coincide are one run (a grid ``protocol = ["phi", "pressure"]`` x
  ``p_max = [a, b]`` gives 1 phi run and 2 pressure runs). Every other field applies to every
  run.
- Everything is validated before anything runs: the file's structure (unknown keys, misplaced
  keys, wrong shapes) and then every run's RunSpec. A RunSpec error is reported at the sweep key
  that set the value: ``sweeps/x.toml: grid.alpha[2] = 0.7: alpha must be in [0, 0.5)``.
  ``SweepError`` carries one line per distinct problem.
"""

from __future__ import annotations

import difflib
import itertools
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import pydantic
from pydantic import BaseModel

from engine.protocols import plan as protocol_plan
from engine.spec import RunSpec, flat_paths

#: Throughput (atom-steps per second per core) for ``jamsweep validate``'s estimated cost: the
#: ``jamsweep bench`` figure of docs/benchmarks.md at the low end of its range on the AMD EPYC
#: VM (20-35 M, eta = 1, N = 4000, phi = 0.66; 5-8 M on the project's first VM, a 2.0 GHz Xeon,
#: before the kernels of 2026-12-17 to 20); dilute states cost less (free-flight shortcut).
THROUGHPUT_ATOM_STEPS_PER_S = 20e6

#: Largest number of runs one sweep file may define (a typo like seed = [1..1e6] is caught).
MAX_RUNS = 100_000

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")

FLAT = flat_paths()                              # flat name -> nested RunSpec path
PATH_TO_FLAT = {p: n for n, p in FLAT.items()}   # nested path -> flat name
BLOCKS = tuple(n for n, f in RunSpec.model_fields.items()
               if isinstance(f.annotation, type) and issubclass(f.annotation, BaseModel))
TOP_LEVEL = ("name", "description", "grid", "defaults", "checkpoint") + BLOCKS
#: Flat names of the pressure block: not applied from the grid to phi-protocol runs.
PRESSURE_FLAT = frozenset(n for n, p in FLAT.items() if p[0] == "pressure")
#: Flat names a protocol's runs never read, so neither a grid axis nor a block applies them
#: (the run keeps the RunSpec default, and its run id does not depend on them): the phi
#: protocol reads no [pressure] field, the pressure protocol only phi_initial of [phi].
UNREAD = {"phi": PRESSURE_FLAT,
          "pressure": frozenset({"phi_max", "phi_min", "dphi", "stop_after_unjammed"})}


def reads(spec, name):
    """Whether a run of ``spec`` reads the flat field ``name`` (``UNREAD``)."""
    return name not in UNREAD.get(spec.protocol, ())


class SweepError(ValueError):
    """A sweep file is invalid. ``messages``: one line per problem, each naming file and key."""

    def __init__(self, messages):
        self.messages = list(messages)
        super().__init__("\n".join(self.messages))


class CheckpointSettings(BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid", frozen=True, strict=True,
                                       allow_inf_nan=False)
    every_states: int = pydantic.Field(10, ge=1, le=1_000_000)
    every_seconds: float = pydantic.Field(60.0, gt=0.0, le=1e7)


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its RunSpec and the grid values that made it."""
    spec: RunSpec
    params: dict

    @property
    def run_id(self) -> str:
        return self.spec.run_id


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: its name, source, grid axes, fixed values and runs (in grid order)."""
    name: str
    path: str
    text: str
    axes: dict
    fixed: dict
    runs: tuple
    checkpoint: CheckpointSettings = field(default_factory=CheckpointSettings)
    description: str = ""

    @property
    def specs(self) -> list:
        return [r.spec for r in self.runs]

    @property
    def run_ids(self) -> list:
        return [r.run_id for r in self.runs]

    @property
    def varying(self) -> list:
        """Flat names whose value differs between the runs that read them (in grid order)."""
        out = []
        for name in self.axes:
            if len({_key(r.spec.flat()[name]) for r in self.runs if reads(r.spec, name)}) > 1:
                out.append(name)
        return out

    def _defaulted_blocks(self) -> list:
        """A protocol or relaxation block that the runs read but the file leaves out entirely:
        its RunSpec defaults (the seed's full protocol: 8501 states from phi = 0.01, or a
        fixed T_R) apply silently otherwise (new-user review)."""
        from engine.spec import flat_paths
        given = set(self.fixed) | set(self.axes)
        out = []
        for block in ("phi", "pressure", "relax"):
            names = [n for n, path in flat_paths().items() if path[0] == block]
            users = [r for r in self.runs
                     if any(reads(r.spec, n) for n in names)]
            if users and not given & set(names):
                flat = users[0].spec.flat()
                values = ", ".join(f"{n} = {flat[n]}" for n in names
                                   if reads(users[0].spec, n) and flat[n] is not None)
                out.append(f"{self.path}: no [{block}] block: its RunSpec defaults apply "
                           f"({values})")
        return out

    def warnings(self) -> list:
        """Settings that are valid but likely not what the physicist meant, one line each.

        A cohesive phi-protocol run whose dphi exceeds 3 phi_min alpha: a decompression step
        rescales every distance by (1 - dphi/phi)^(-1/3), i.e. stretches a contact by about
        dphi/(3 phi) of its length. A contact at rest sits near the force-free distance
        (1 - 2 alpha) ell_c, and a stretch past the stabilising attractive range (alpha ell_c
        wide, regime (ii) of seed Fig. 2) puts it in the destabilising regime: the cohesive
        network tears apart in one step (the accuracy study does this on purpose, which is why
        it is not an error).
        """
        out, seen = self._defaulted_blocks(), set()
        for r in self.runs:
            s = r.spec
            if s.protocol != "phi" or s.alpha == 0:
                continue
            bound = 3 * s.phi.phi_min * s.alpha
            key = (s.alpha, s.phi.dphi, s.phi.phi_min)
            if s.phi.dphi > bound and key not in seen:
                seen.add(key)
                out.append(f"{self.path}: dphi = {s.phi.dphi:g} > 3 phi_min alpha = {bound:.3g} "
                           f"at alpha = {s.alpha:g}: a decompression step stretches every "
                           "contact by about dphi/(3 phi), past the stabilising attractive "
                           "range alpha, which tears the cohesive network apart at once (valid, "
                           "but keep dphi below ~3 phi alpha to follow the cohesive branch)")
        return out

    def plan(self) -> dict:
        """The JSON-ready plan: sweep name, checkpoint settings, run ids and flat specs."""
        return {"sweep": self.name, "description": self.description, "n_runs": len(self.runs),
                "varying": self.varying, "checkpoint": self.checkpoint.model_dump(),
                "runs": [{"run_id": r.run_id, "params": r.params, "spec": r.spec.flat()}
                         for r in self.runs]}


# --- loading ------------------------------------------------------------------------------------

def load_sweep(path) -> Sweep:
    """Read and validate a sweep file; raises SweepError (file and key named) if it is invalid."""
    label = str(path)
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SweepError([f"{label}: no such sweep file"]) from None
    except IsADirectoryError:
        raise SweepError([f"{label}: is a directory, not a sweep file"]) from None
    except UnicodeDecodeError as e:
        raise SweepError([f"{label}: not UTF-8 text ({e.reason} at byte {e.start})"]) from None
    except OSError as e:
        raise SweepError([f"{label}: cannot read: {e.strerror}"]) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SweepError([f"{label}: not valid TOML: {e}"]) from None
    return parse_sweep(data, label, text)


def parse_sweep(data: dict, label: str = "<sweep>", text: str = "") -> Sweep:
    """Validate a parsed sweep (a dict as tomllib returns it) and expand its grid."""
    errors = []

    def err(msg):
        if msg not in errors:
            errors.append(msg)

    for key in data:
        if key not in TOP_LEVEL:
            hint = ("; RunSpec fields go in [grid] or [defaults]" if key in FLAT
                    else _suggest(key, TOP_LEVEL))
            err(f"{label}: {key}: unknown top-level key{hint}; allowed: {', '.join(TOP_LEVEL)}")

    name = data.get("name")
    if name is None:
        err(f"{label}: name: missing; every sweep needs a name (the results sub-directory)")
    elif not isinstance(name, str) or not NAME_RE.match(name):
        err(f"{label}: name = {_show(name)}: must be a string of letters, digits, '.', '_' or "
            "'-' starting with a letter or digit (at most 100 characters)")
    description = data.get("description", "")
    if not isinstance(description, str):
        err(f"{label}: description = {_show(description)}: must be a string")

    source = {}    # flat name -> sweep key where it is set (outside the grid)
    fixed = {}     # flat name -> value (defaults and blocks)
    axes = {}      # flat name -> list of values

    grid = data.get("grid")
    if grid is None:
        err(f"{label}: grid: missing; a sweep needs a [grid] table with at least one axis "
            "(for a single run give each axis one value, e.g. seed = [1])")
    elif not isinstance(grid, dict):
        err(f"{label}: grid = {_show(grid)}: must be a table of axes ([grid])")
    elif not grid:
        err(f"{label}: grid: empty; give at least one axis, e.g. seed = [1]")
    else:
        for key, values in grid.items():
            if key not in FLAT:
                hint = (f"; [{key}] is a block: its fields are grid axes by their flat names "
                        f"({', '.join(n for n, p in FLAT.items() if p[0] == key)})"
                        if key in BLOCKS else _suggest(key, FLAT))
                err(f"{label}: grid.{key}: unknown RunSpec field{hint}")
            elif not isinstance(values, list):
                err(f"{label}: grid.{key} = {_show(values)}: a grid axis must be a list of "
                    f"values, e.g. {key} = [{_show(values)}]")
            elif not values:
                err(f"{label}: grid.{key} = []: empty axis; give at least one value")
            else:
                seen = {}
                for i, v in enumerate(values):
                    k = _key(v)
                    if k in seen:
                        err(f"{label}: grid.{key}[{i}] = {_show(v)}: repeats grid.{key}"
                            f"[{seen[k]}]; every value of an axis must be different")
                    seen.setdefault(k, i)
                axes[key] = values

    defaults = data.get("defaults", {})
    if not isinstance(defaults, dict):
        err(f"{label}: defaults = {_show(defaults)}: must be a table ([defaults])")
        defaults = {}
    for key, value in defaults.items():
        if key not in FLAT:
            err(f"{label}: defaults.{key}: unknown RunSpec field{_suggest(key, FLAT)}")
        elif key in axes:
            err(f"{label}: defaults.{key}: also a grid axis (grid.{key}); set it in one place")
        else:
            source[key], fixed[key] = f"defaults.{key}", value

    for block in BLOCKS:
        if block in data:
            _walk_block(data[block], (block,), label, axes, source, fixed, err)

    checkpoint = CheckpointSettings()
    if "checkpoint" in data:
        ck = data["checkpoint"]
        if not isinstance(ck, dict):
            err(f"{label}: checkpoint = {_show(ck)}: must be a table ([checkpoint])")
        else:
            try:
                checkpoint = CheckpointSettings.model_validate(ck)
            except pydantic.ValidationError as e:
                for d in e.errors():
                    k = ".".join(str(x) for x in d["loc"])
                    if d["type"] == "extra_forbidden":
                        err(f"{label}: checkpoint.{k}: unknown key{_suggest(k, CheckpointSettings.model_fields)}"
                            f"; allowed: {', '.join(CheckpointSettings.model_fields)}")
                    else:
                        info = CheckpointSettings.model_fields[k]
                        err(f"{label}: checkpoint.{k} = {_show(d['input'])}: "
                            f"{_describe(k, d, info)}")

    if errors:
        raise SweepError(errors)

    n = math.prod(len(v) for v in axes.values())
    if n > MAX_RUNS:
        raise SweepError([f"{label}: grid: {n} combinations; at most {MAX_RUNS} runs per sweep "
                          f"({' x '.join(f'{k}: {len(v)}' for k, v in axes.items())})"])

    # A field one protocol does not read is applied only to the runs that read it (module
    # docstring), which validate it; one that no run of the sweep reads is an error, and its
    # values are checked on their own, so that no bad value goes unreported.
    protocols = set(axes.get("protocol", [fixed.get("protocol", "phi")]))
    for k, where, kind, values in (
            [(k, source[k], "field", [fixed[k]]) for k in fixed]
            + [(k, f"grid.{k}", "axis", axes[k]) for k in axes]):
        if not all(k in UNREAD.get(p, ()) for p in protocols):
            continue
        other = next(p for p in UNREAD if k not in UNREAD[p])
        shown = f"{where} = {_show(values[0])}" if kind == "field" else where
        err(f"{label}: {shown}: a {other}-protocol {kind}, but no run uses the {other} "
            f"protocol; remove it, or run the {other} protocol too (grid.protocol)")
        path = FLAT[k]
        for i, v in enumerate(values):
            try:
                _model_at(path[:-1]).model_validate({path[-1]: v})
            except pydantic.ValidationError as e:
                for d in e.errors():
                    d = {**d, "loc": path[:-1] + tuple(d["loc"])}
                    key = where if kind == "field" else f"grid.{k}[{i}]"
                    err(_translate(d, label, {k: key}, {})[1])
    if errors:
        raise SweepError(errors)

    runs, ids = [], set()
    model_errors = {}    # core message -> [count, first combination]
    # the combinations whose checks between fields ran: RunSpec makes them only once every
    # field is in range, so they are counted over these (docs/running.md)
    checked = 0
    names = list(axes)
    for idx in itertools.product(*(range(len(axes[k])) for k in names)):
        chosen = {k: axes[k][i] for k, i in zip(names, idx)}
        where = {k: f"grid.{k}[{i}]" for k, i in zip(names, idx)}
        protocol = chosen.get("protocol", fixed.get("protocol", "phi"))
        unread = UNREAD.get(protocol, frozenset())
        values = {k: v for k, v in fixed.items() if k not in unread}
        params = {}
        for k, v in chosen.items():
            if k in unread:
                continue
            values[k], params[k] = v, v
        if "N" not in values:
            raise SweepError([f"{label}: N: not set; give the number of particles as a grid "
                              "axis (grid.N = [256]) or in [defaults]"])
        try:
            # (a field this run does not read is validated by the runs that do)
            spec = RunSpec.from_flat(values)
        except pydantic.ValidationError as e:
            keys = {**source, **where}
            bad_field = False
            for d in e.errors():
                field_err, msg = _translate(d, label, keys, values)
                if field_err:
                    err(msg)
                    bad_field = True
                else:
                    entry = model_errors.setdefault(msg, [0, chosen])
                    entry[0] += 1
            checked += not bad_field
            continue
        except ValueError as e:     # from_flat's own checks (cannot happen after the walk)
            err(f"{label}: {e}")
            continue
        checked += 1
        if spec.run_id not in ids:
            ids.add(spec.run_id)
            runs.append(Run(spec, params))

    for msg, (count, combo) in model_errors.items():
        if n > 1 and count < n:
            combo_text = ", ".join(f"{k} = {_show(v)}" for k, v in combo.items()
                                   if len(axes[k]) > 1)
            # (RunSpec's cross-field checks stop at a combination's first failure)
            first = "; a combination reports only its first such error" if len(
                model_errors) > 1 else ""
            among = (f"{count} of {n} grid combinations" if checked == n else
                     "every grid combination whose fields are in range" if count == checked
                     else f"{count} of the {checked} grid combinations whose fields are in "
                     "range")
            msg += f" (in {among}, e.g. {combo_text}{first})"
        err(msg)
    if errors:
        raise SweepError(errors)
    return Sweep(name=name, path=label, text=text, axes=axes, fixed=fixed, runs=tuple(runs),
                 checkpoint=checkpoint, description=description)


def _walk_block(table, path, label, axes, source, fixed, err):
    """Check one block table against the RunSpec section at ``path``; collect its leaves."""
    key = ".".join(path)
    model = _model_at(path)
    if not isinstance(table, dict):
        err(f"{label}: {key} = {_show(table)}: must be a table ([{key}] or {path[-1]} = {{...}})")
        return
    for k, v in table.items():
        sub = path + (k,)
        if k not in model.model_fields:
            allowed = ", ".join(model.model_fields)
            err(f"{label}: {key}.{k}: unknown key in [{key}]{_suggest(k, model.model_fields)}; "
                f"allowed: {allowed}")
            continue
        ann = model.model_fields[k].annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            _walk_block(v, sub, label, axes, source, fixed, err)
            continue
        flat = PATH_TO_FLAT[sub]
        skey = ".".join(sub)
        if flat in axes:
            err(f"{label}: {skey} = {_show(v)}: also a grid axis (grid.{flat}); set it in one place")
        elif flat in source:
            err(f"{label}: {skey} = {_show(v)}: also set as {source[flat]}; set it in one place")
        else:
            source[flat], fixed[flat] = skey, v


def _model_at(path):
    model = RunSpec
    for p in path:
        model = model.model_fields[p].annotation
    return model


def _field_at(path):
    model = _model_at(path[:-1])
    return model.model_fields[path[-1]]


# --- error translation --------------------------------------------------------------------------

_LEAD = re.compile(r"^(?P<path>[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)(?P<idx>(?:\[\d+\])*) = "
                   r"(?P<val>[^:]*): (?P<rest>.*)$", re.S)


def _translate(d, label, keys, values):
    """A pydantic error of a run's RunSpec -> (is a single-field error, sweep-file message)."""
    loc = tuple(d["loc"])
    leaf = tuple(x for x in loc if isinstance(x, str))
    index = "".join(f"[{x}]" for x in loc if isinstance(x, int))
    if leaf in PATH_TO_FLAT:
        flat = PATH_TO_FLAT[leaf]
        key = keys.get(flat, ".".join(leaf) + " (default)")
        info = _field_at(leaf)
        return True, f"{label}: {key}{index} = {_show(d['input'])}: {_describe(flat, d, info)}"
    # a model-level (consistency) error: "phi.phi_max = 0.3: must be > phi.phi_initial = 0.5"
    msg = str(d.get("ctx", {}).get("error", d["msg"]))
    m = _LEAD.match(msg)
    if m and tuple(m["path"].split(".")) in PATH_TO_FLAT:
        flat = PATH_TO_FLAT[tuple(m["path"].split("."))]
        key = keys.get(flat, m["path"] + " (default)")
        rest = _rename(m["rest"], keys)
        return False, f"{label}: {key}{m['idx']} = {m['val']}: {rest}"
    return False, f"{label}: {_rename(msg, keys)}"


def _rename(text, keys):
    """Replace nested RunSpec names (phi.phi_initial) in a message by the sweep keys that set them."""
    for flat, path in sorted(FLAT.items(), key=lambda kv: -len(".".join(kv[1]))):
        if len(path) > 1 and flat in keys:
            text = re.sub(rf"(?<![\w.]){re.escape('.'.join(path))}(?![\w])", keys[flat], text)
    return text


_TYPE_WORDS = {
    "int_type": "an integer", "int_parsing": "an integer", "int_from_float": "an integer",
    "float_type": "a number", "float_parsing": "a number", "string_type": "a string",
    "bool_type": "true or false", "list_type": "a list", "finite_number": "a finite number",
}


def _describe(flat, d, info):
    """'alpha must be in [0, 0.5)' and the like, from the error type and the field's bounds."""
    rng = _range(info)
    t = d["type"]
    why = f" ({info.description})" if info.description else ""
    if t in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        return f"{flat} must be {rng}{why}" if rng else f"{flat}: {d['msg']}"
    if t == "literal_error":
        return f"{flat} must be one of {d['ctx']['expected']}"
    if t in _TYPE_WORDS:
        what = _TYPE_WORDS[t] + (f" {rng}" if rng else "")
        if t == "finite_number":
            what += " (not nan or inf)"
        if isinstance(d.get("input"), bool) and t != "bool_type":
            what += ", not a boolean"
        return f"{flat} must be {what}{why if rng else ''}"
    return f"{flat}: {d['msg']}"


def _range(info):
    lo = hi = None
    for m in info.metadata:
        for attr, bound in (("ge", "lo"), ("gt", "lo"), ("le", "hi"), ("lt", "hi")):
            v = getattr(m, attr, None)
            if v is not None:
                if bound == "lo":
                    lo = (attr, v)
                else:
                    hi = (attr, v)
    if lo and hi:
        return (f"in {'[' if lo[0] == 'ge' else '('}{_num(lo[1])}, {_num(hi[1])}"
                f"{']' if hi[0] == 'le' else ')'}")
    if lo:
        return f"{'>=' if lo[0] == 'ge' else '>'} {_num(lo[1])}"
    if hi:
        return f"{'<=' if hi[0] == 'le' else '<'} {_num(hi[1])}"
    return ""


def _num(v):
    if isinstance(v, int):
        return str(v)
    return f"{v:g}".replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")


def _suggest(key, choices):
    close = difflib.get_close_matches(str(key), list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _show(v):
    """A value as it would be written in TOML."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(_show(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_show(x)}" for k, x in v.items()) + "}"
    return str(v)


def _key(v):
    """A hashable identity for a grid value (0 and 0.0 are the same value, true and 1 are not)."""
    if isinstance(v, list):
        return ("list",) + tuple(_key(x) for x in v)
    if isinstance(v, dict):
        return ("dict",) + tuple(sorted((k, _key(x)) for k, x in v.items()))
    if isinstance(v, bool):
        return ("bool", v)
    if isinstance(v, (int, float)):
        return ("num", float(v))
    return (type(v).__name__, v)


# --- cost ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Cost:
    """Estimated work of one run: states and atom-steps (low: relax.time per state; high:
    relax.time_max per state for the "converged" mode, which stops early only at rest)."""
    states: int
    atom_steps_low: float
    atom_steps_high: float

    def seconds(self, throughput=THROUGHPUT_ATOM_STEPS_PER_S):
        return self.atom_steps_low / throughput, self.atom_steps_high / throughput


def estimate_cost(spec: RunSpec) -> Cost:
    """states x relaxation steps x N (plus the oscillatory G's MD steps where it is measured).

    The linear-response G is a sparse solve and not counted; the exact free-flight shortcuts of
    the dilute states make real runs cheaper than the high estimate.
    """
    steps = protocol_plan(spec)
    n = len(steps)
    rx, dt = spec.relax, spec.engine.dt
    low = rx.time / dt
    high = low if rx.mode == "fixed" else (rx.time_max or 10 * rx.time) / dt
    g = spec.measure.G
    g_states = 0 if g.method == "none" else len(range(0, n, g.every))
    g_steps = 0.0
    if g.method == "oscillatory":
        g_steps = g.cycles * 2 * math.pi / g.omega / dt
    elif g.method == "quasistatic":
        g_steps = 2 * low
    extra = g_states * g_steps
    return Cost(n, (n * low + extra) * spec.N, (n * high + extra) * spec.N)


def seedless_id(spec: RunSpec) -> str:
    """The run id of ``spec`` with seed 0: two runs share it when only their seeds differ."""
    return spec.model_copy(update={"seed": 0}).run_id


def measured_times(results_dir, write_index=True, prefer=None) -> dict[str, dict[str, float]]:
    """Wall times of the complete runs in ``results_dir``, by seedless id (``seedless_id``):
    {seedless id: {run id: total_wall_time in s}}, over every sweep in the directory.

    They come from the catalog's records (``total_wall_time``, the wall time of the sessions
    that made the result, an interrupted one's up to its last checkpoint). A record whose
    stored spec no longer validates (a file of an older RunSpec) is left out: nothing says
    its cost is that of a run of today's spec. ``write_index=False`` leaves the directory
    untouched (the catalog's index is brought up to date in memory only). A run stored in
    several sweeps (``Store.adopt`` copies a shared run) counts once, with the time of its copy
    in the sweep ``prefer`` if it has one.
    """
    from catalog import index
    from catalog.records import COMPLETE
    out: dict[str, dict[str, float]] = {}
    if not Path(results_dir).is_dir():
        return out
    for rec in index.update_index(results_dir, write=write_index):
        t, js = rec.get("total_wall_time"), rec.get("spec_json")
        if rec.get("status") != COMPLETE or not isinstance(js, str) or t is None:
            continue
        try:
            spec = RunSpec.model_validate_json(js)
        except ValueError:
            continue
        if math.isfinite(t) and t > 0 and spec.run_id == rec.get("run_id"):
            group = out.setdefault(seedless_id(spec), {})
            if spec.run_id not in group or rec.get("sweep") == prefer:
                group[spec.run_id] = float(t)
    return out

"""Run configs as dataclasses: flags from the fields, printed at start, saved beside checkpoints.

A training command declares its config as a ``@dataclass`` whose fields have defaults (and
optionally ``field(metadata={"help": ...})``). :func:`add_config_arguments` turns the fields into
flags (``batch_size`` -> ``--batch-size``; ``bool`` -> ``--x/--no-x``; ``tuple[int, int]`` -> two
values), :func:`config_from_args` builds the config back, :func:`print_config` prints it and
:func:`save_config` writes ``config.json`` (with the dataclass's name) so that a resumed run can
check that it continues the same run (:func:`load_config`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import typing
from typing import Any, TextIO, TypeVar

T = TypeVar("T")

CONFIG_FILE = "config.json"


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_config_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    """Adds one flag per field of the dataclass ``cls`` (defaults from the fields)."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc,operator]
        helptext = f.metadata.get("help", "")
        helptext = f"{helptext} (default: {default})" if helptext else f"default: {default}"
        origin = typing.get_origin(tp)
        if tp is bool:
            parser.add_argument(
                _flag(f.name), action=argparse.BooleanOptionalAction, default=default, help=helptext
            )
        elif origin is tuple:
            args = typing.get_args(tp)
            parser.add_argument(
                _flag(f.name),
                type=args[0],
                nargs=len(args),
                default=default,
                metavar=f.name.upper(),
                help=helptext,
            )
        elif origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
            inner = next(a for a in typing.get_args(tp) if a is not type(None))
            parser.add_argument(_flag(f.name), type=inner, default=default, help=helptext)
        elif tp in (int, float, str):
            parser.add_argument(_flag(f.name), type=tp, default=default, help=helptext)
        else:
            raise TypeError(
                f"config field {cls.__name__}.{f.name}: type {tp} has no command-line form"
            )


def config_from_args(cls: type[T], args: argparse.Namespace) -> T:
    """The dataclass ``cls`` from parsed flags (tuples from the lists argparse makes)."""
    hints = typing.get_type_hints(cls)
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        v = getattr(args, f.name)
        if typing.get_origin(hints[f.name]) is tuple and v is not None:
            v = tuple(v)
        kw[f.name] = v
    return cls(**kw)


def config_dict(cfg: Any) -> dict[str, Any]:
    """The config as a JSON-ready dict with its class name under ``"_config"``."""
    d = dataclasses.asdict(cfg)
    return {"_config": type(cfg).__name__, **d}


def print_config(cfg: Any, file: TextIO | None = None) -> None:
    """Prints the config (JSON) on stderr (or ``file``)."""
    out = sys.stderr if file is None else file
    print(f"config {type(cfg).__name__}:", file=out)
    print(json.dumps(dataclasses.asdict(cfg), indent=2, sort_keys=True), file=out, flush=True)


def save_config(cfg: Any, out_dir: str | pathlib.Path) -> pathlib.Path:
    """Writes ``out_dir/config.json`` (created if needed); returns its path."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    p = out / CONFIG_FILE
    tmp = p.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(config_dict(cfg), indent=2, sort_keys=True) + "\n")
    tmp.replace(p)
    return p


def load_config(cls: type[T], path: str | pathlib.Path) -> T:
    """Reads a config written by :func:`save_config`. A different class or unknown fields raise
    ``ValueError`` naming them (a resumed run must be the same kind of run)."""
    p = pathlib.Path(path)
    if p.is_dir():
        p = p / CONFIG_FILE
    d = json.loads(p.read_text())
    name = d.pop("_config", None)
    if name != cls.__name__:  # type: ignore[attr-defined]
        raise ValueError(f"{p}: holds a {name} config, not {cls.__name__}")  # type: ignore[attr-defined]
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"{p}: unknown fields {unknown} for {cls.__name__}")  # type: ignore[attr-defined]
    for k, v in d.items():
        if typing.get_origin(hints[k]) is tuple and isinstance(v, list):
            d[k] = tuple(v)
    return cls(**d)


def differences(a: Any, b: Any) -> dict[str, tuple[Any, Any]]:
    """Fields whose values differ between two configs of the same class."""
    da, db = dataclasses.asdict(a), dataclasses.asdict(b)
    return {k: (da[k], db.get(k)) for k in da if da[k] != db.get(k)}


def command_line(
    prog: str,
    cfg: Any,
    out: str | pathlib.Path,
    ship_name: str = "",
    always: tuple[str, ...] = (),
    skip: tuple[str, ...] = ("threads", "log_every"),
) -> str:
    """The command that makes a run (for model cards): ``prog --out OUT``, the fields in
    ``always``, then every other field that differs from its default (``skip``: fields that do
    not change what is trained), and ``--ship NAME``."""
    parts = [prog, f"--out {out}"]
    fields = dataclasses.fields(cfg)
    for f in sorted(fields, key=lambda f: f.name not in always):
        v, d = getattr(cfg, f.name), f.default
        if f.name in skip or (v == d and f.name not in always):
            continue
        flag = _flag(f.name)
        if isinstance(v, bool):
            parts.append(flag if v else "--no-" + flag[2:])
        elif isinstance(v, tuple):
            parts.append(f"{flag} " + " ".join(str(x) for x in v))
        else:
            parts.append(f"{flag} {v}")
    if ship_name:
        parts.append(f"--ship {ship_name}")
    return " ".join(parts)

"""`semarflow train CONFIG --dry-run`: the resolved config, key by key, with where each value
came from (default, a config file of the `base:` chain, or --set), and which of the release
switches (training.release_switches) select the release's behaviour. Creates nothing."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml

from semarflow_core.errors import InputError
from training.config import DEFAULTS, FREE_FORM, load_config, parse_override
from training.release_switches import SWITCHES, behaviour, value_at


def _chain(path: Path, seen: tuple[Path, ...] = ()) -> list[tuple[Path, dict[str, Any]]]:
    """The files of a `base:` chain in merge order (bases first), each with its own keys."""
    path = path.resolve()
    if path in seen:
        raise InputError(f"{path}: circular 'base:' chain")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except FileNotFoundError:
        raise InputError(f"config not found: {path}") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: a config must be a YAML mapping")
    bases = data.pop("base", None) or []
    out: list[tuple[Path, dict[str, Any]]] = []
    for b in [bases] if isinstance(bases, str) else bases:
        out += _chain(path.parent / b, (*seen, path))
    return [*out, (path, data)]


def _leaves(node: Any, prefix: tuple[str, ...] = ()) -> dict[tuple[str, ...], Any]:
    """Leaf keys of a config mapping; free-form lists (data.stages, ...) are one leaf."""
    if isinstance(node, dict) and prefix not in FREE_FORM:
        out: dict[tuple[str, ...], Any] = {}
        for k, v in node.items():
            out.update(_leaves(v, (*prefix, str(k))))
        return out
    return {prefix: node}


def sources(path: str | Path, overrides: list[str] | None = None) -> dict[str, str]:
    """Per leaf key of the resolved config: "default", the file that set it last, or
    "--set" (an override of a key inside a free-form list marks that list)."""
    where = {".".join(k): "default" for k in _leaves(DEFAULTS)}
    repo = Path.cwd().resolve()
    for file, data in _chain(Path(path)):
        try:
            name = str(file.relative_to(repo))
        except ValueError:
            name = str(file)
        for k in _leaves(data):
            where[".".join(k)] = name
    for text in overrides or []:
        keys, _ = parse_override(text)
        for n in range(len(keys), 0, -1):
            if ".".join(keys[:n]) in where or n == 1:
                where[".".join(keys[:n])] = "--set"
                break
    return where


def report(path: str | Path, overrides: list[str] | None = None) -> str:
    """The text `--dry-run` prints: one `key: value  # source` line per leaf key, then
    the release switches and whether each selects the release's behaviour."""
    cfg = load_config(path, overrides)
    src = sources(path, overrides)
    lines = [f"# resolved config of {path} (nothing was created)"]
    for key, value in _leaves(cfg).items():
        name = ".".join(key)
        lines.append(f"{name}: {json.dumps(value)}  # {src.get(name, 'default')}")
    lines.append("# release switches (docs/method.md, 'Release:' paragraphs)")
    which_of = behaviour(cfg)
    for sw in SWITCHES:
        value, which = value_at(cfg, sw.key), which_of[sw.key]
        lines.append(f"# {sw.key}: {json.dumps(value)} = {which} "
                     f"(release {json.dumps(sw.release)}, this code {json.dumps(sw.ours)}; "
                     f"from {src.get(sw.key, 'default')})")
    return "\n".join(lines)

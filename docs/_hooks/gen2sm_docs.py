"""MkDocs hook of gen2sm's documentation site (declared in ``mkdocs.yml`` under ``hooks:``).

* **Generated tables.** A page that holds a marker ``<!-- gen2sm:NAME -->`` gets, at build time, the
  table NAME rendered from the package's own sources instead of a copy kept by hand:

  - ``protocol-table``: the paper-protocol table, :func:`gen2sm.eval.protocol.protocol_table_markdown`;
  - ``protocol-settings``: the One-2-3-45 settings ``--protocol paper`` makes (its config,
    ``gen2sm/configs/protocol/paper.yaml``, and the repeats by dataset kind, ``ONE2345_REPEATS``)
    beside the defaults of ``gen2sm/configs/elevation/one2345.yaml``;
  - ``presets``: what each ``gen2sm/configs/preset/*.yaml`` sets;
  - ``config-groups``: every config group, its default (``gen2sm/configs/gen2sm.yaml``) and its options;
  - ``config-options``: each option with the comment its YAML file opens with;
  - ``knobs``: the shared knobs of ``gen2sm.yaml``, their defaults and comments.

  An unknown marker fails the build.
* **Figures.** The benchmark figures and the model card's training plot stay where they are in the
  repository; :func:`on_files` adds them to the site under ``figures/`` (:data:`FIGURES`).

Nothing here imports gen2sm (so neither torch): ``gen2sm/eval/protocol.py`` needs only the standard
library and is loaded from its file, and the configs are read as YAML. :func:`render` is what the
hook puts in place of a marker; ``tests/eval/test_protocol.py`` checks it against the package.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from functools import lru_cache
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "gen2sm" / "configs"
PROTOCOL_FILE = ROOT / "gen2sm" / "eval" / "protocol.py"

#: the site's figures (``figures/NAME``) and the repository files they are
FIGURES = {
    "figures/view_sets_layouts.png": "benchmarks/results/view_sets/layouts.png",
    "figures/frontier_oracle_s1.png": "benchmarks/results/frontier/oracle_s1/report_16x3/frontier.png",
    "figures/shipped_training.png": "gen2sm/assets/shipped/training.png",
}

MARKER = re.compile(r"<!--\s*gen2sm:([a-z-]+)\s*-->")

#: the config groups in the order the primary config's defaults list names them, then the groups it does not
#: choose (the matchers, built by name; the protocols, ``gen2sm eval --protocol``)
GROUPS = ("preset", "backbone", "generator", "score", "search", "elevation", "roll", "initializer", "masker", "matcher",
          "protocol")


@lru_cache(maxsize=1)
def protocol_module():
    """``gen2sm/eval/protocol.py`` loaded from its file (standard library only: no gen2sm import, no torch)."""
    spec = importlib.util.spec_from_file_location("_gen2sm_docs_protocol", PROTOCOL_FILE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is made
    spec.loader.exec_module(module)
    return module


def _load(path: Path) -> dict:
    return yaml.safe_load(path.read_text(encoding="utf-8")) or {}


def _cell(value) -> str:
    """A table cell: a value as YAML writes it, in a code span; ``|`` escaped."""
    text = value if isinstance(value, str) else yaml.safe_dump(value, default_flow_style=True, width=10**6).strip()
    if text.endswith("\n..."):
        text = text[: -len("\n...")]
    return f"`{text}`".replace("|", "\\|")


def _header_comment(path: Path) -> str:
    """The comment lines a YAML file opens with (``# @package`` lines and a leading defaults list skipped)."""
    lines, started = [], False
    for raw in path.read_text(encoding="utf-8").splitlines():
        line = raw.strip()
        if line.startswith("# @package"):
            continue
        if line.startswith("#"):
            lines.append(line.lstrip("#").strip())
            started = True
        elif started or (line and not line.startswith(("defaults:", "-"))):
            break
    return " ".join(lines)


def _primary_defaults() -> dict[str, str]:
    """``{group: default option}`` of ``gen2sm.yaml``'s defaults list."""
    out = {}
    for entry in _load(CONFIGS / "gen2sm.yaml").get("defaults", []):
        if isinstance(entry, dict):
            out.update({str(k): str(v) for k, v in entry.items()})
    return out


def _group_overrides(cfg: dict) -> dict[str, str]:
    """``{group: option}`` of a config's ``override /group: option`` defaults entries."""
    out = {}
    for entry in cfg.get("defaults", []) or []:
        if isinstance(entry, dict):
            for key, value in entry.items():
                if str(key).startswith("override /"):
                    out[str(key)[len("override /"):]] = str(value)
    return out


def _escape(text: str) -> str:
    """Free text for a table cell or a list item: outside its code spans no HTML (``<seed>``) and no
    emphasis (``*``); ``|`` escaped everywhere."""
    parts = text.split("`")
    for i in range(0, len(parts), 2):  # the even parts lie outside code spans
        parts[i] = parts[i].replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace("*", "\\*")
    return "`".join(parts).replace("|", "\\|")


def protocol_table() -> str:
    """The paper-protocol table (:func:`gen2sm.eval.protocol.protocol_table_markdown`)."""
    return protocol_module().protocol_table_markdown()


def protocol_settings() -> str:
    """What ``--protocol paper`` sets for One-2-3-45 per dataset kind, beside ``elevation/one2345.yaml``'s defaults."""
    protocol = protocol_module()
    kinds = {"gso": "GSO", "navi": "NAVI", "other": "other data"}
    paper = _load(CONFIGS / "protocol" / "paper.yaml")
    fixed: dict = dict(_group_overrides(paper))  # the group the protocol chooses: elevation=one2345
    fixed.update({f"elevation.{k}": v for k, v in paper.get("elevation", {}).items()})
    written = {kind: {**fixed, "elevation.repeats": protocol.ONE2345_REPEATS[kind]} for kind in kinds}
    defaults = {"elevation": _primary_defaults()["elevation"]}
    defaults.update({f"elevation.{k}": v for k, v in _load(CONFIGS / "elevation" / "one2345.yaml").items()
                     if not k.startswith("_")})
    keys = list(dict.fromkeys(k for settings in written.values() for k in settings))
    lines = ["| key | gen2sm's default | " + " | ".join(f"`--protocol paper`, {v}" for v in kinds.values()) + " |",
             "|" + "---|" * (2 + len(kinds))]
    for key in keys:
        row = [f"`{key}`", _cell(defaults[key]) if key in defaults else "—"]
        row += [_cell(written[kind][key]) if key in written[kind] else "—" for kind in kinds]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def presets() -> str:
    """What each preset sets: its group choices and the knobs it changes."""
    primary = _load(CONFIGS / "gen2sm.yaml")
    defaults = _primary_defaults()
    lines = ["| preset | n_views | n_samples | n_samples_refine | search | other groups | other settings |",
             "|---|---|---|---|---|---|---|"]
    for path in sorted((CONFIGS / "preset").glob("*.yaml")):
        cfg = _load(path)
        groups = _group_overrides(cfg)
        knobs = {k: v for k, v in cfg.items() if k != "defaults"}
        main = [_cell(knobs.pop(k, primary.get(k))) for k in ("n_views", "n_samples", "n_samples_refine")]
        search = groups.pop("search", defaults["search"])
        other_groups = ", ".join(f"`{g}={o}`" for g, o in groups.items()) or "—"
        other = ", ".join(f"`{k}`: {_cell(v)}" for k, v in knobs.items()) or "—"
        lines.append(f"| `{path.stem}` | " + " | ".join(main) + f" | `{search}` | {other_groups} | {other} |")
    return "\n".join(lines) + "\n"


def config_groups() -> str:
    """Each config group, its default and its options."""
    defaults = _primary_defaults()
    lines = ["| group | default (`compose(None)`) | options |", "|---|---|---|"]
    for group in GROUPS:
        options = sorted(p.stem for p in (CONFIGS / group).glob("*.yaml"))
        lines.append(f"| `{group}` | `{defaults.get(group, '—')}` | " + ", ".join(f"`{o}`" for o in options) + " |")
    return "\n".join(lines) + "\n"


def config_options() -> str:
    """Each option of each group with the comment its file opens with."""
    defaults = _primary_defaults()
    out = []
    for group in GROUPS:
        out.append(f"**{group}** (`gen2sm/configs/{group}/`)\n")
        for path in sorted((CONFIGS / group).glob("*.yaml")):
            mark = " (default)" if defaults.get(group) == path.stem else ""
            comment = _escape(_header_comment(path)) or "(no comment in its file)"
            out.append(f"- `{group}={path.stem}`{mark}: {comment}")
        out.append("")
    return "\n".join(out)


def knobs() -> str:
    """The shared knobs of ``gen2sm.yaml``: default and the comment on its line."""
    values = _load(CONFIGS / "gen2sm.yaml")
    comments = {}
    for raw in (CONFIGS / "gen2sm.yaml").read_text(encoding="utf-8").splitlines():
        found = re.match(r"^([A-Za-z_][\w]*):[^#]*?(?:#\s*(.*))?$", raw)
        if found:
            comments[found.group(1)] = (found.group(2) or "").strip()
    lines = ["| knob | default | what it is |", "|---|---|---|"]
    for key, value in values.items():
        if key == "defaults":
            continue
        lines.append(f"| `{key}` | {_cell(value)} | {_escape(comments.get(key, '')) or '—'} |")
    return "\n".join(lines) + "\n"


RENDERERS = {
    "protocol-table": protocol_table,
    "protocol-settings": protocol_settings,
    "presets": presets,
    "config-groups": config_groups,
    "config-options": config_options,
    "knobs": knobs,
}


def render(name: str) -> str:
    """The markdown a ``<!-- gen2sm:NAME -->`` marker becomes.

    Raises:
        KeyError: an unknown NAME.
    """
    if name not in RENDERERS:
        raise KeyError(f"unknown generated table {name!r}; known: {', '.join(RENDERERS)}")
    return RENDERERS[name]()


def expand(markdown: str) -> str:
    """``markdown`` with every marker replaced by its table (a blank line on each side)."""
    return MARKER.sub(lambda m: "\n" + render(m.group(1)) + "\n", markdown)


# ---- MkDocs events ------------------------------------------------------------------------------


def on_page_markdown(markdown, page, config, files):
    try:
        return expand(markdown)
    except KeyError as exc:
        from mkdocs.exceptions import PluginError

        raise PluginError(f"{page.file.src_uri}: {exc.args[0]}") from exc


def on_files(files, config):
    from mkdocs.structure.files import File

    for uri, source in FIGURES.items():
        path = ROOT / source
        if not path.is_file():
            from mkdocs.exceptions import PluginError

            raise PluginError(f"the figure {source} ({uri}) is missing")
        files.append(File.generated(config, uri, abs_src_path=str(path)))
    return files

"""Griffe extension of gen2sm's API pages (``mkdocs.yml``: the python handler's ``extensions``).

gen2sm's docstrings are Google-style sections with Sphinx roles and literals in the text. Markdown
knows neither, so before the docstrings are rendered this extension rewrites, in each docstring's text:

* ``:class:`~gen2sm.x.Y``` (and ``:func:``, ``:meth:``, ``:attr:``, ``:data:``, ``:mod:``, ``:exc:``,
  ``:obj:``) into an *optional* cross-reference: a link where the target has an API page, else plain
  code (an optional reference never fails ``mkdocs build --strict``); ``~`` shows the last name only;
  a name without its module is looked up in the docstring's own scope;
* ``:math:`x``` into ``x`` in code, and a ``.. math::`` directive into a code block.

The source files are not changed.
"""

from __future__ import annotations

import html
import re

import griffe

ROLE = re.compile(r":(?:py:)?(class|func|meth|attr|data|mod|exc|obj):`([^`]+)`")
MATH_ROLE = re.compile(r":math:`([^`]+)`")
MATH_DIRECTIVE = re.compile(r"^(?P<indent>[ \t]*)\.\. math::[ \t]*(?P<first>.*)$", re.MULTILINE)


def _identifier(obj: griffe.Object, target: str) -> str:
    """The full path of ``target`` as written in ``obj``'s docstring (unchanged when it cannot be resolved)."""
    target = target.lstrip(".")
    if target.startswith("gen2sm"):
        return target
    head, _, rest = target.partition(".")
    scope: griffe.Object | None = obj
    while scope is not None:
        try:
            full = scope.resolve(head)
        except Exception:  # griffe.NameResolutionError, or an alias it cannot follow
            scope = scope.parent
            continue
        return f"{full}.{rest}" if rest else full
    return target


def _role(obj: griffe.Object, match: re.Match) -> str:
    text = match.group(2).strip()
    shown_short = text.startswith("~")
    target = text.lstrip("~")
    if "<" in target and target.endswith(">"):  # :class:`title <target>`
        title, target = target[:-1].split("<", 1)
        shown = title.strip()
    else:
        shown = target.rsplit(".", 1)[-1] if shown_short else target
    if match.group(1) in ("func", "meth") and not shown.endswith(")"):
        shown += "()"
    identifier = html.escape(_identifier(obj, target.strip()), quote=True)
    return f'<autoref identifier="{identifier}" optional><code>{html.escape(shown)}</code></autoref>'


def _math_blocks(text: str) -> str:
    """Each ``.. math::`` directive (its first line and the more indented lines below it) as a fenced code block."""
    lines, out, i = text.split("\n"), [], 0
    while i < len(lines):
        found = MATH_DIRECTIVE.match(lines[i])
        if not found:
            out.append(lines[i])
            i += 1
            continue
        indent = found.group("indent")
        body = [found.group("first").strip()] if found.group("first").strip() else []
        i += 1
        while i < len(lines) and (not lines[i].strip() or len(lines[i]) - len(lines[i].lstrip()) > len(indent)):
            if lines[i].strip() or (i + 1 < len(lines) and lines[i + 1].strip()
                                    and len(lines[i + 1]) - len(lines[i + 1].lstrip()) > len(indent)):
                body.append(lines[i].strip())
                i += 1
            else:
                break
        out += ["", f"{indent}```text", *[f"{indent}{b}" for b in body if b], f"{indent}```", ""]
    return "\n".join(out)


def convert(text: str, obj: griffe.Object) -> str:
    """``text`` with its Sphinx roles and math directives rewritten (module docstring)."""
    text = _math_blocks(text)
    text = MATH_ROLE.sub(lambda m: f"`{m.group(1)}`", text)
    # a reST paragraph that ends in "::" introduces the indented literal block below it: "text:"
    text = re.sub(r"(?m)(\S)::[ \t]*$", r"\1:", text)
    return ROLE.sub(lambda m: _role(obj, m), text)


class SphinxRoles(griffe.Extension):
    """Rewrites each docstring once the object tree is built (module docstring)."""

    def _rewrite(self, obj: griffe.Object) -> None:
        if not obj.is_alias and obj.docstring is not None:
            obj.docstring.value = convert(obj.docstring.value, obj)  # idempotent: a second pass finds no role

    def on_object(self, *, obj: griffe.Object, loader: griffe.GriffeLoader, **kwargs) -> None:
        self._rewrite(obj)

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs) -> None:
        self._rewrite(pkg)  # the top package itself (on_object covers its members)

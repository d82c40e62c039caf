"""A griffe extension for the documentation build: renders railgym's reStructuredText-flavoured docstrings as
Markdown.

railgym's docstrings are written to read well in ``help()``: literal blocks introduced by ``::``, doctest
examples (``>>>``), and roles such as ``:class:`Scenario```. Markdown knows none of these, so before
mkdocstrings renders a docstring this extension

* fences every doctest run (``>>>`` / ``...`` lines and their output) as a ``pycon`` block;
* turns a paragraph ending in ``::`` and the indented block after it into a paragraph ending in ``:`` and a
  fenced ``text`` block;
* writes roles (``:class:`x```, ``:mod:```, ``:meth:```, ``:func:```, ``:attr:```, ``:data:```) as code spans.

It changes only what the documentation site shows; the docstrings themselves stay as they are.
"""

from __future__ import annotations

import re

import griffe

ROLE = re.compile(r":(?:py:)?(?:class|mod|meth|func|attr|data|obj|exc):`~?([^`]+)`")


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip(" "))


def to_markdown(text: str) -> str:
    """The docstring ``text`` with doctests and ``::`` literal blocks fenced and roles as code spans."""
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    fence = False
    while i < len(lines):
        line = lines[i]
        stripped = line.strip()
        if stripped.startswith("```"):
            fence = not fence
            out.append(line)
            i += 1
            continue
        if fence:
            out.append(line)
            i += 1
            continue
        if stripped.startswith(">>>"):
            ind = " " * _indent(line)
            block = []
            while i < len(lines) and lines[i].strip():
                block.append(lines[i][len(ind):] if lines[i].startswith(ind) else lines[i].strip())
                i += 1
            out += [f"{ind}```pycon", *[ind + b for b in block], f"{ind}```"]
            continue
        if stripped.endswith("::") and not stripped.startswith(".."):
            base = _indent(line)
            j = i + 1
            while j < len(lines) and not lines[j].strip():
                j += 1
            if j < len(lines) and _indent(lines[j]) > base:
                head = ROLE.sub(lambda m: f"`{m.group(1)}`", line.rstrip()[:-2].rstrip())
                if head.strip():
                    out.append(head + ":")
                out.append("")
                block_ind = _indent(lines[j])
                block = []
                k = j
                while k < len(lines) and (not lines[k].strip() or _indent(lines[k]) >= block_ind):
                    block.append(lines[k][block_ind:] if lines[k].strip() else "")
                    k += 1
                while block and not block[-1]:
                    block.pop()
                ind = " " * base
                out += [f"{ind}```text", *[(ind + b) if b else "" for b in block], f"{ind}```", ""]
                i = k
                continue
        out.append(ROLE.sub(lambda m: f"`{m.group(1)}`", line))
        i += 1
    return "\n".join(out)


class RstDocstrings(griffe.Extension):
    """Rewrite each object's docstring with :func:`to_markdown` when griffe loads it."""

    def on_instance(self, *, obj: griffe.Object, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = to_markdown(obj.docstring.value)

"""The documentation build's docstring conversion (docs/_griffe/rst_docstrings.py) and the site's pages."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytest.importorskip("griffe")
_spec = importlib.util.spec_from_file_location("rst_docstrings", ROOT / "docs" / "_griffe" / "rst_docstrings.py")
rst = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rst)


def test_doctest_runs_are_fenced_with_their_output():
    text = "Example:\n\n    >>> x = 1\n    >>> x + 1\n    2\n\nAfter."
    assert rst.to_markdown(text) == "Example:\n\n    ```pycon\n    >>> x = 1\n    >>> x + 1\n    2\n    ```\n\nAfter."


def test_literal_block_after_double_colon_is_fenced():
    text = "The law::\n\n    r = a - b\n      + c\n\nNext paragraph."
    out = rst.to_markdown(text)
    assert out.startswith("The law:\n\n```text\nr = a - b\n  + c\n```\n")  # dedented, indentation kept
    assert out.rstrip().endswith("Next paragraph.") and "::" not in out


def test_roles_become_code_spans_and_fences_are_left_alone():
    text = "See :class:`~railgym.scenarios.Scenario` and :meth:`x.y`::\n\n    a\n\n```python\n:class:`kept`\n```"
    out = rst.to_markdown(text)
    assert out.startswith("See `railgym.scenarios.Scenario` and `x.y`:")
    assert "```python\n:class:`kept`\n```" in out


def test_design_document_has_its_sections():
    design = (ROOT / "docs" / "design.md").read_text()
    for title in ("Torque constant", "Load-torque model", "Discretisation", "Creepage at standstill",
                  "Polach formulation", "Presets", "Numerics"):
        assert re.search(rf"^## {re.escape(title)}$", design, re.M), title

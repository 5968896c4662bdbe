"""A griffe extension for the API pages: the docstrings' reStructuredText bits, as Markdown.

ladjax's docstrings are Google style, read as Markdown by mkdocstrings, but they also use
Sphinx roles (:func:`x`, :class:`~a.b.C`) and literal-block markers (``Quick use::``),
which Markdown would print as they are. This rewrites them in the loaded docstrings only
(the source is untouched): a role becomes inline code of its target (the last component
for ``~`` targets, the text for ``text <target>``), and a trailing ``::`` a single colon
(the indented block after it is already a code block in Markdown).
"""

from __future__ import annotations

import re

import griffe

ROLE = re.compile(r":(?:py:)?(?:func|class|mod|data|meth|attr|exc|obj|const):`([^`]+)`")
LITERAL = re.compile(r"(?<=\S)::$", re.MULTILINE)


def _role(match: re.Match) -> str:
    target = match.group(1).strip()
    if "<" in target and target.endswith(">"):
        target = target[: target.index("<")].strip()
    elif target.startswith("~"):
        target = target[1:].rsplit(".", 1)[-1]
    return f"`{target}`"


def markdown(text: str) -> str:
    """``text`` with Sphinx roles as inline code and ``::`` block markers as ``:``."""
    return LITERAL.sub(":", ROLE.sub(_role, text))


class RstToMarkdown(griffe.Extension):
    def on_instance(self, *, obj: griffe.Object, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = markdown(obj.docstring.value)

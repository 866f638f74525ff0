"""Names as text in owks' Markdown reports: a class or mesh name (``a|b``, ``<script>``, ``x](javascript:...)``,
``q$^$``) is shown as written and never becomes markup, a link or a table column."""

from __future__ import annotations

import re
from urllib.parse import quote

#: Markdown's punctuation that can start or end markup, and ``|`` (table cells), escaped by a backslash; not the
#: backtick, which owks' own notes use for commands (a code span holds no link or HTML).
_MARKDOWN = re.compile(r"([\\*_{}\[\]()#+!|~$])")


def md(text: object) -> str:
    """``text`` for a Markdown document (and the HTML a renderer makes of it): ``&``, ``<``, ``>`` as entities,
    Markdown's punctuation backslash-escaped, line breaks as spaces."""
    s = str(text).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return _MARKDOWN.sub(r"\\\1", " ".join(s.splitlines()))


def md_link(label: object, target: str) -> str:
    """A Markdown link to the file ``target`` (percent-encoded: no name ends the link early) shown as ``label``."""
    return f"[{md(label)}]({quote(target)})"

"""A subcommand's ``--help`` from its module docstring: the text after the title, without reST markup."""

from __future__ import annotations

import re


def description(doc: str) -> str:
    """The paragraphs after the first line of ``doc``, with ``:role:`x``` and ````x```` as plain x."""
    body = doc.split("\n\n", 1)[1] if "\n\n" in doc else doc
    body = re.sub(r":\w+:`~?([^`]+)`", r"\1", body)
    return body.replace("``", "").strip()


def example(*lines: str) -> str:
    """The epilog of a subcommand: its example command lines."""
    return "example:\n" + "\n".join(f"  {ln}" for ln in lines)

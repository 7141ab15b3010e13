"""Text into the Lab tab's markdown, a student's or a lab's: never raw HTML (viser renders it unsanitised)."""

from __future__ import annotations

from rip_dash.ui.rig.rig_texts import escape

__all__ = ["answer_label", "lab_markdown", "plain"]


def answer_label(j: int) -> str:
    """The label of the ``j``-th (0-based) question's answer box in a step: ``"Answer 1"``.

    Not ``"Q1"``: the paper's weight matrices are Q1-Q4, which the labs ask about.
    """
    return f"Answer {j + 1}"


def plain(text: str) -> str:
    """Text shown as itself: markdown's characters escaped, ``<`` as an entity."""
    return escape(text.replace("<", "&lt;"))


def lab_markdown(markdown: str) -> str:
    """A lab's own markdown, with no raw HTML."""
    return markdown.replace("<", "&lt;")

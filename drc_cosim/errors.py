"""The errors of ``drc_cosim``, and the one "did you mean" helper every name check uses."""

from __future__ import annotations

import difflib

__all__ = ["CosimError", "UnknownNameError", "suggest", "close_matches"]


class CosimError(Exception):
    """A scenario or FMU problem detected by the master, with a message meant for the user."""


class UnknownNameError(CosimError, KeyError):
    """An FMU path, component, variable or scenario key that does not exist; the message lists what does."""

    def __str__(self) -> str:  # KeyError would quote the message
        return self.args[0]


def close_matches(name: str, choices) -> list[str]:
    """Up to three entries of `choices` spelled like `name`: the same but for case, difflib
    ratio >= 0.6, or one name starting the other (``start_values`` -> ``start``)."""
    choices = sorted(choices)
    close = [c for c in choices if c.lower() == name.lower() and c != name]
    close += [c for c in difflib.get_close_matches(name, choices, n=3, cutoff=0.6) if c not in close]
    stems = [c for c in choices if c not in close and min(len(c), len(name)) >= 3
             and (name.startswith(c) or c.startswith(name))]
    return (close + stems)[:3]


def suggest(name: str, choices, what: str, limit: int = 40) -> str:
    """A sentence naming close matches of `name` among `choices`, then (some of) all choices."""
    choices = sorted(choices)
    close = close_matches(name, choices)
    hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    shown = ", ".join(choices[:limit]) + (f", ... ({len(choices) - limit} more)" if len(choices) > limit else "")
    return f"{hint} Available {what}: {shown or '(none)'}."

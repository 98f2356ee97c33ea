"""The one exception root, and the errors every layer shares.

Every error this system raises on purpose derives from :class:`TampError`, so a
caller can tell "the system refused" from "the system broke" with one ``except``.
Two families matter to users:

- :class:`InputError`: something from outside is wrong (a scene file, a flag, a log
  file, a payload). It names where (file, field path) and what, in one line; the
  ``tamp`` command prints that line and exits 2, never a traceback.
- everything else (:class:`TampError`): the system cannot do what was asked (a
  solver that is missing, a backend that is not installed); exit 1 with the line.

Normal outcomes (a step is infeasible, an episode ends, a plan must be replanned) are
results, not exceptions; the only exception that carries such an outcome is
:class:`StepInfeasible`, inside the motion core, where it unwinds a search.
Service-specific errors (a NatNet mapping, a checkpoint) subclass these where they
are raised.
"""

from __future__ import annotations


class TampError(Exception):
    """Root of every error raised on purpose by this system."""


def one_line(text: str) -> str:
    """``text`` with its control characters escaped (a newline as ``\\n``), so it stays one line.

    Bad input quotes bad input: a field named "\\n" in a scene file must not break the
    error about it over two lines.
    """
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class InputError(TampError):
    """Bad input from outside: ``source`` (file or channel), ``where`` (field path) and ``what``.

    The message is the one line a user sees: ``source: where: what`` (parts that are
    empty are left out; control characters escaped).
    """

    def __init__(self, what: str, *, source: str = "", where: str = "") -> None:
        self.source = source
        self.where = where
        self.what = what
        super().__init__(one_line(": ".join(part for part in (source, where, what) if part)))


class SceneError(InputError):
    """A scene is wrong: which file (``path``), which field (JSON path ``field_path``), and what."""

    def __init__(self, path: str, field_path: str, what: str) -> None:
        super().__init__(what, source=path, where=field_path)

    @property
    def path(self) -> str:
        return self.source

    @property
    def field_path(self) -> str:
        return self.where


class GoalError(InputError):
    """A goal literal that does not parse or uses a predicate wrongly (the loader adds file and path)."""


class StepError(InputError):
    """A plan step's text that is no step: ``text`` is what was given."""

    def __init__(self, text: str, what: str) -> None:
        self.text = text
        super().__init__(what, where=f"step {text!r}")


class WorldError(InputError):
    """A world snapshot (a motion request's world) that cannot be used: bad scene, bad pose, unreadable mesh."""


class StepInfeasible(TampError):
    """The motion core's verdict on one step, unwinding its search: ``stage``, ``reason``, ``object``."""

    def __init__(self, stage: str, reason: str, obj: str = "") -> None:
        super().__init__(reason)
        self.stage = stage
        self.reason = reason
        self.obj = obj

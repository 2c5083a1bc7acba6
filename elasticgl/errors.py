"""Errors the user can fix: one line, no traceback."""

from __future__ import annotations


class UserError(ValueError):
    """A problem with the user's input: a file, a field or a value.

    The message is one line that names the file, field or value and what is allowed.
    The CLI prints it as ``elasticgl: error: <message>`` and exits with status 2.

    It is a :class:`ValueError`, so a program that calls the library catches every bad
    value with ``except ValueError`` (CONVENTIONS.md, "Errors").
    """

    exit_status = 2

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))


class FoldWarning(UserWarning):
    """The controls fold the warp: ``T(y) = y + d(y)`` is not invertible somewhere.

    :meth:`elasticgl.Renderer.render` (so :func:`elasticgl.warp` and :func:`elasticgl.render`)
    warns with it, naming the offending vectors; the picture tears there (docs/method.md 4.4).
    ``report`` is the :class:`~elasticgl.core.folds.FoldReport`. Turn it into an error with
    ``warnings.simplefilter("error", FoldWarning)``.
    """

    def __init__(self, message: str, report: object = None) -> None:
        super().__init__(message)
        self.report = report


class ConvergenceWarning(UserWarning):
    """Some pixels' inverse warp did not converge: the render may be wrong there.

    The Newton solve of ``y + d(y) = x`` (docs/method.md 4.2) ran out of steps before its
    residual fell below 1e-3 px, which happens near folds and where a vector is almost
    strong enough to fold (``d0`` close to ``sqrt(e) sigma``). Raise ``iterations``, or
    weaken or widen the vectors.
    """

"""Which derivations rows a mutation test moves: the ``@flips(...)`` decorator.

A mutation test declares the rows whose verdict it moves, ``@flips("(9)")``; while it runs,
every :class:`derivations.core.Row` it builds is recorded (and the rows a fixture hands it,
such as the report's own), and the test fails unless each declared row was seen with at
least two statuses: the verdict of the paper's definitions and the one a mutation gives
(a check computed once cannot show that). The audit in ``test_derivations.py`` reads the
declarations (``test.flips``) without running anything and requires one for every row.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable
from typing import Any

from derivations.core import Row


def _rows_in(value: Any) -> Iterable[Row]:
    if isinstance(value, Row):
        yield value
    elif isinstance(value, list | tuple):
        yield from (v for v in value if isinstance(v, Row))


def flips(*equations: str) -> Callable[[Callable], Callable]:
    """Declare that the decorated test moves the verdict of each row in ``equations``."""

    def decorate(test: Callable) -> Callable:
        @functools.wraps(test)
        def recorded(*args: Any, **kwargs: Any) -> Any:
            seen: dict[str, set[str]] = {}
            for value in (*args, *kwargs.values()):
                for r in _rows_in(value):
                    seen.setdefault(r.equation, set()).add(r.status)
            build = Row.__init__

            def recording(self: Row, *a: Any, **k: Any) -> None:
                build(self, *a, **k)
                seen.setdefault(self.equation, set()).add(self.status)

            Row.__init__ = recording
            try:
                result = test(*args, **kwargs)
            finally:
                Row.__init__ = build
            still = {eq: sorted(seen.get(eq, ())) for eq in equations if len(seen.get(eq, ())) < 2}
            assert not still, f"{test.__name__} does not move these rows (statuses seen): {still}"
            return result

        recorded.flips = equations
        return recorded

    return decorate

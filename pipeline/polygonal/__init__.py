"""The polygonal reconstruction strategy (seed paper strategy 2, automated).

``polygonal(inputs, judge, progress) -> (Judged, report)``; see :mod:`.build`.
"""

from .build import polygonal

__all__ = ["polygonal"]

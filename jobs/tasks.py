"""Task and queue names shared by the API (producer) and the worker (consumer).

The API enqueues by name with ``send_task`` and never imports the worker; the
worker registers its functions under the same names.
"""

from __future__ import annotations

RECONSTRUCT_TASK = "to2cad.reconstruct"
#: default queue; ``TO2CAD_QUEUE_NAME`` renames it (tests isolate themselves this way)
DEFAULT_QUEUE = "to2cad"

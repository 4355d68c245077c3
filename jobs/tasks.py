"""Task and queue names shared by the API (producer) and the worker (consumer).

The API enqueues by name with ``send_task`` and never imports the worker; the
worker registers its functions under the same names.
"""

from __future__ import annotations

RECONSTRUCT_TASK = "to2cad.reconstruct"
#: POSTs a finished job to its callback_url (same queue; never awaited by a task)
WEBHOOK_TASK = "to2cad.webhook"
#: default queue; ``TO2CAD_QUEUE_NAME`` renames it (tests isolate themselves this way)
DEFAULT_QUEUE = "to2cad"

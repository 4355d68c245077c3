"""``to2cad.webhook(job_id, attempt)``: POST a finished job's JSON to its ``callback_url``.

A task of its own on the job queue, enqueued when a job reaches a terminal
state, so a reconstruction never waits for a slow receiver. A failed attempt
enqueues the next one with exponential backoff (``TO2CAD_WEBHOOK_BACKOFF_S``
x 2^(attempt-1)) up to ``TO2CAD_WEBHOOK_MAX_ATTEMPTS``; every attempt is a row
the job JSON shows under ``webhook.deliveries``. A re-delivered message of an
attempt already recorded (or of a job already delivered) does nothing.
"""

from __future__ import annotations

import logging

from celery import Task

from jobs.jobjson import job_json
from jobs.keys import KeyStore
from jobs.logs import job_logger
from jobs.queue import enqueue_webhook
from jobs.tasks import WEBHOOK_TASK
from jobs.webhooks import InvalidCallback, check_callback_url, deliver
from worker.celery_app import app
from worker.tasks import runtime

log = logging.getLogger(__name__)


@app.task(name=WEBHOOK_TASK, bind=True, acks_late=True)
def deliver_webhook(self: Task, job_id: str, attempt: int = 1) -> None:
    rt = runtime()
    settings = rt.settings
    jlog = job_logger(__name__, job_id, attempt=attempt)
    job = rt.ledger.get(job_id)
    if job is None or not job.callback_url or not job.status.is_terminal:
        return
    if any(d.ok for d in job.deliveries) or any(d.attempt >= attempt for d in job.deliveries):
        return  # delivered already, or a duplicate message of this attempt
    # the submitting key's own secret, else the service-wide one
    secret = (KeyStore(rt.ledger.engine).webhook_secret(job.key_id) if job.key_id else None
              ) or settings.webhook_secret
    if secret is None:
        jlog.warning("webhook not sent: TO2CAD_WEBHOOK_SECRET is not set (nor a key secret)")
        return
    try:
        url = check_callback_url(job.callback_url, allow_private=settings.webhook_allow_private)
    except InvalidCallback as exc:  # permanent: no retries
        rt.ledger.record_delivery(job_id, attempt, job.callback_url, status_code=None,
                                  error=f"refused: {exc}", seconds=0.0)
        jlog.warning("webhook refused: %s", exc)
        return
    body = job_json(job, settings.public_url or "",
                    webhook_max_attempts=settings.webhook_max_attempts).model_dump_json()
    result = deliver(url, body.encode(), secret=secret,
                     event=f"job.{job.status.value}", delivery_id=f"{job_id}.{attempt}",
                     timeout_s=settings.webhook_timeout_s)
    rt.ledger.record_delivery(job_id, attempt, url, status_code=result.status_code,
                              error=result.error, seconds=result.seconds)
    if result.ok:
        jlog.info("webhook delivered (HTTP %s)", result.status_code)
        return
    if attempt >= settings.webhook_max_attempts:
        jlog.error("webhook failed after %d attempts: %s", attempt, result.error)
        return
    countdown = settings.webhook_backoff_s * 2 ** (attempt - 1)
    jlog.warning("webhook attempt %d failed (%s); next in %.1f s", attempt, result.error,
                 countdown)
    enqueue_webhook(app, job_id, attempt + 1, countdown_s=countdown)

"""Prometheus text exposition (format 0.0.4) of the service, computed from the ledger.

Every figure comes from the database (or the broker) that all processes
share, so any API process answers for the whole deployment; no
per-process counters, no extra dependency.
"""

from __future__ import annotations

from collections.abc import Callable

from sqlalchemy import case, func, select

from jobs.ledger import Ledger
from jobs.models import StageEvent, WebhookDelivery
from jobs.states import JobStatus

#: upper bounds (s) of the stage duration histogram buckets
STAGE_BUCKETS_S = (0.5, 1, 2, 5, 10, 30, 60, 120, 300, 600, 1800)


def _line(name: str, value: float, **labels: str) -> str:
    number = "NaN" if value != value else f"{value:g}"
    if labels:
        text = ",".join(f'{k}="{_escape(v)}"' for k, v in labels.items())
        return f"{name}{{{text}}} {number}"
    return f"{name} {number}"


def _escape(value: str) -> str:
    return value.replace("\\", "\\\\").replace("\n", "\\n").replace('"', '\\"')


def _header(name: str, kind: str, text: str) -> list[str]:
    return [f"# HELP {name} {text}", f"# TYPE {name} {kind}"]


def stage_histograms(ledger: Ledger) -> list[str]:
    columns = [func.sum(case((StageEvent.seconds <= b, 1), else_=0)) for b in STAGE_BUCKETS_S]
    query = (select(StageEvent.stage, func.count(), func.coalesce(func.sum(StageEvent.seconds), 0),
                    *columns)
             .where(StageEvent.seconds.is_not(None)).group_by(StageEvent.stage))
    name = "to2cad_stage_duration_seconds"
    lines = _header(name, "histogram", "Duration of finished pipeline stages.")
    with ledger.engine.connect() as connection:
        for stage, count, total, *cumulative in connection.execute(query):
            for bound, n in zip(STAGE_BUCKETS_S, cumulative, strict=True):
                lines.append(_line(f"{name}_bucket", int(n or 0), stage=stage, le=f"{bound:g}"))
            lines.append(_line(f"{name}_bucket", int(count), stage=stage, le="+Inf"))
            lines.append(_line(f"{name}_sum", float(total), stage=stage))
            lines.append(_line(f"{name}_count", int(count), stage=stage))
    return lines


def webhook_lines(ledger: Ledger) -> list[str]:
    ok = (WebhookDelivery.status_code >= 200) & (WebhookDelivery.status_code < 300)
    query = select(func.count(), func.coalesce(func.sum(case((ok, 1), else_=0)), 0))
    with ledger.engine.connect() as connection:
        total, delivered = connection.execute(query.select_from(WebhookDelivery)).one()
    name = "to2cad_webhook_attempts_total"
    return [*_header(name, "counter", "Webhook delivery attempts by result."),
            _line(name, int(delivered), result="ok"),
            _line(name, int(total) - int(delivered), result="failed")]


def render(ledger: Ledger, queue: str, depth: Callable[[], int]) -> str:
    """The whole exposition; ``depth`` reads the broker (a failure is reported, not raised)."""
    counts = ledger.count_by_status()
    lines = _header("to2cad_jobs", "gauge", "Jobs in the ledger by state.")
    lines += [_line("to2cad_jobs", counts.get(s.value, 0), state=s.value) for s in JobStatus]
    lines += stage_histograms(ledger)
    lines += webhook_lines(ledger)
    try:
        waiting, up = float(depth()), 1
    except Exception:
        waiting, up = float("nan"), 0
    lines += _header("to2cad_queue_depth", "gauge", "Messages waiting in the job queue.")
    lines.append(_line("to2cad_queue_depth", waiting, queue=queue))
    lines += _header("to2cad_broker_up", "gauge", "1 if the broker answered.")
    lines.append(_line("to2cad_broker_up", up))
    return "\n".join(lines) + "\n"

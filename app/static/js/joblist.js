// The job list: live status, a progress bar per job, stage name and elapsed time,
// cancel (active jobs) and delete (finished jobs, with an inline confirmation).

import { ApiError } from "./api.js";
import { elapsed, h, seconds, shortId, stageLabel, TERMINAL, when } from "./format.js";
import { store } from "./store.js";
import { toast } from "./toast.js";

export function progressBar(job) {
  const value = job.status === "succeeded" ? 100 : Math.round(100 * (job.progress?.fraction || 0));
  return h("div.progress", {
    role: "progressbar", "aria-valuemin": 0, "aria-valuemax": 100, "aria-valuenow": value,
    "aria-label": `Progress of job ${shortId(job.id)}`, "data-status": job.status,
  }, h("div.progress-fill", { style: `width:${value}%` }));
}

export function statusBadge(job) {
  return h(`span.badge.s-${job.status}`, { "data-status": job.status }, job.status);
}

/** A cancel/delete button; deleting a finished job asks once more on the same button. */
export function actionButton(job, { onDeleted } = {}) {
  const active = !TERMINAL.has(job.status);
  const label = active ? "Cancel" : "Delete";
  const btn = h("button.btn.btn-small.btn-quiet", {
    type: "button", "data-action": active ? "cancel" : "delete",
    "aria-label": `${label} job ${shortId(job.id)}`, title: active ? "Stop this job" : "Delete the job and its files",
  }, label);
  let armed = null;
  btn.addEventListener("click", async (e) => {
    e.preventDefault();
    e.stopPropagation();
    if (!active && !armed) {
      btn.textContent = "Confirm delete";
      btn.classList.add("btn-danger");
      armed = setTimeout(() => { armed = null; btn.textContent = label; btn.classList.remove("btn-danger"); }, 4000);
      return;
    }
    clearTimeout(armed);
    btn.disabled = true;
    try {
      const what = await store.remove(job.id);
      toast(`Job ${shortId(job.id)} ${what}.`);
      if (what === "deleted" && onDeleted) onDeleted();
    } catch (exc) {
      btn.disabled = false;
      if (exc instanceof ApiError) toast(`${exc.code}: ${exc.message}`, "error");
      else throw exc;
    }
  });
  return btn;
}

function clock(iso) {
  const d = new Date(iso);
  return isFinite(d) ? d.toLocaleTimeString("en-GB", { hour: "2-digit", minute: "2-digit" }) : "";
}

function row(job, selectedId) {
  const name = store.nameOf(job) || `job ${shortId(job.id)}`;
  const variant = job.parent_id ? h("span.tag", { title: `Variant of job ${job.parent_id}` },
    `variant ×${job.params?.thickness_scale ?? "?"}`) : null;
  const li = h("li.job-row", {
    "data-job-id": job.id, "data-status": job.status,
    "aria-current": job.id === selectedId ? "page" : null,
  },
  h("div.job-row-top",
    h("a.job-name", { href: `#/jobs/${job.id}`, title: job.id }, name),
    variant,
    statusBadge(job)),
  progressBar(job),
  h("div.job-row-bottom",
    h("span.job-stage", {}, stageLabel(job)),
    h("time.job-time", { datetime: job.created_at, title: `Submitted ${when(job.created_at)}` }, clock(job.created_at)),
    h("span.job-elapsed", { "data-elapsed": "" }, seconds(elapsed(job))),
    actionButton(job)));
  if (job.status === "failed" && job.error) li.title = job.error.message;
  return li;
}

export function mountJobList(root, { selected }) {
  const list = root.querySelector("#job-list");
  const count = root.querySelector("#job-count");
  const status = root.querySelector("#job-list-status");

  const rows = new Map(); // id -> {sig, li}: rows are replaced only when their job changed

  const render = () => {
    const jobs = store.sorted();
    const current = selected();
    const lis = jobs.map((job) => {
      const p = job.progress || {};
      const sig = [job.status, p.stage, p.step, p.fraction, job.id === current, store.nameOf(job),
        job.parent_id].join("|");
      const known = rows.get(job.id);
      if (known && known.sig === sig) return known.li;
      const li = row(job, current);
      if (known) {
        const hadFocus = known.li.contains(document.activeElement);
        known.li.replaceWith(li);
        if (hadFocus) li.querySelector("a")?.focus();
      }
      rows.set(job.id, { sig, li });
      return li;
    });
    for (const id of [...rows.keys()]) if (!store.jobs.has(id)) { rows.get(id).li.remove(); rows.delete(id); }
    const inOrder = lis.every((li, i) => list.children[i] === li) && list.children.length === lis.length;
    if (!inOrder) list.replaceChildren(...lis);
    count.textContent = jobs.length ? `${jobs.length}${jobs.length >= 100 && store.total > jobs.length ? "+" : ""}` : "";
    if (store.error) {
      status.hidden = false;
      status.className = "notice error";
      status.textContent = `Cannot load jobs: ${store.error.code}: ${store.error.message}`;
    } else if (store.loaded && !jobs.length) {
      status.hidden = false;
      status.className = "empty";
      status.textContent = "No jobs yet. Upload an STL to start.";
    } else {
      status.hidden = true;
    }
  };
  store.addEventListener("change", render);
  // Elapsed time of running jobs ticks without a re-render.
  setInterval(() => {
    for (const li of list.querySelectorAll(".job-row")) {
      const job = store.jobs.get(li.dataset.jobId);
      if (job && !TERMINAL.has(job.status)) li.querySelector("[data-elapsed]").textContent = seconds(elapsed(job));
    }
  }, 1000);
  return { render };
}

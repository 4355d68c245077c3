// Entry point: wires the upload form, the job list and the hash router
// (#/ = overview, #/jobs/<id> = one job's page).

import { apiKey, setApiKey } from "./api.js";
import { h } from "./format.js";
import { mountJobList } from "./joblist.js";
import { renderJobPage, timings } from "./jobpage.js";
import { store } from "./store.js";
import { toast } from "./toast.js";
import { mountUpload } from "./upload.js";

const main = document.getElementById("main");
let page = null;

function currentJobId() {
  const m = location.hash.match(/^#\/jobs\/([^/?#]+)/);
  return m ? decodeURIComponent(m[1]) : null;
}

function route() {
  page?.dispose();
  page = null;
  const id = currentJobId();
  document.body.dataset.view = id ? "job" : "home";
  if (id) {
    page = renderJobPage(main, id);
    document.title = `Job ${id.slice(0, 8)} · to2cad`;
  } else {
    document.title = "to2cad";
    main.replaceChildren(h("div.placeholder", {},
      h("h2", {}, "No job selected"),
      h("p", {}, "Upload a topology-optimisation STL on the left, or pick a job from the list, to see its 3D preview, figures and downloads.")));
  }
  jobList.render();
}

const jobList = mountJobList(document, { selected: currentJobId });
mountUpload(document, {
  onCreated(job, { filename, startedAt }) {
    store.remember(job.id, filename);
    timings.uploads[job.id] = startedAt;
    store.put(job);
    toast(`Job ${job.id.slice(0, 8)} queued: ${filename}.`);
    location.hash = `#/jobs/${job.id}`;
  },
});

// API key (only needed once the service has keys): a small dialog.
const keyDialog = document.getElementById("key-dialog");
const keyInput = document.getElementById("key-input");
const keyButton = document.getElementById("key-button");
const showKeyState = () => { keyButton.textContent = apiKey() ? "API key ✓" : "API key"; };
keyButton.addEventListener("click", () => { keyInput.value = apiKey(); keyDialog.showModal(); });
keyDialog.addEventListener("close", () => {
  if (keyDialog.returnValue === "save") { setApiKey(keyInput.value.trim()); showKeyState(); store.refresh(); }
});
showKeyState();

window.addEventListener("hashchange", route);
route();
store.start();

// Short status messages in a polite live region (screen readers announce them).

export function toast(text, kind = "info", ms = 3000) {
  const region = document.getElementById("toasts");
  if (!region) return;
  const el = document.createElement("div");
  el.className = `toast ${kind}`;
  el.setAttribute("role", kind === "error" ? "alert" : "status");
  el.textContent = text;
  region.append(el);
  while (region.children.length > 2) region.firstElementChild.remove(); // the newest two
  setTimeout(() => el.remove(), kind === "error" ? ms * 2 : ms);
}

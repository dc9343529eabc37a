// Small helpers to build the panel: elements from tags, text that is never parsed as HTML.

export function h(tag, attributes = {}, ...children) {
  const element = document.createElement(tag);
  for (const [key, value] of Object.entries(attributes)) {
    if (value === undefined || value === null || value === false) continue;
    if (key.startsWith("on")) element.addEventListener(key.slice(2).toLowerCase(), value);
    else if (key === "class") element.className = value;
    else if (key === "dataset") Object.assign(element.dataset, value);
    else element.setAttribute(key, value === true ? "" : value);
  }
  for (const child of children.flat()) {
    if (child === undefined || child === null || child === false) continue;
    element.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return element;
}

export function show(container, ...children) {
  container.replaceChildren(...children.flat().filter(Boolean));
}

export function metres(m) {
  if (m === null || m === undefined) return "–";
  return m >= 1000 ? `${(m / 1000).toFixed(2)} km` : `${m.toFixed(0)} m`;
}

export function percent(p) {
  return `${(100 * p).toFixed(p < 0.01 && p > 0 ? 2 : 1)}%`;
}

let toastTimer;
export function toast(message) {
  const element = document.getElementById("toast");
  element.textContent = message;
  element.classList.add("shown");
  clearTimeout(toastTimer);
  toastTimer = setTimeout(() => element.classList.remove("shown"), 4000);
}

export function progressBar() {
  const bar = h("div", { style: "width: 0%" });
  const text = h("div", { class: "muted" });
  const element = h("div", { class: "job" }, h("div", { class: "progress" }, bar), text);
  return {
    element,
    update(job) {
      bar.style.width = `${Math.round(100 * job.progress)}%`;
      text.textContent = `${job.status} · ${Math.round(100 * job.progress)}% · ${job.message || ""}`;
    },
  };
}

// Who is signed in and what the page shows above the panel, shared by every view.

import { h, show } from "./dom.js";

export const session = { role: null, boat: null, config: null };

export function crumbs(...links) {
  show(document.getElementById("crumbs"), links.map(([text, href]) => h("a", { href }, text)));
}

export function canPlan() {
  return ["planner", "operator", "admin"].includes(session.role);
}

export function canOperate() {
  return ["operator", "admin"].includes(session.role);
}

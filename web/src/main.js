// Start-up: server config, the caller's role, the login form, and the hash router.

import { api } from "./api.js";
import { h, show, toast } from "./dom.js";
import { lakeMap } from "./map.js";
import { crumbs, session } from "./state.js";
import { areasView, areaView } from "./views/areas.js";
import { missionView, newMissionView } from "./views/mission.js";
import { policyView } from "./views/policy.js";
import { liveView } from "./views/live.js";
import { studiesView, studyView } from "./views/studies.js";

const ROUTES = [
  [/^#?\/?$/, () => areasView()],
  [/^#\/areas\/(\d+)$/, (m) => areaView(Number(m[1]))],
  [/^#\/areas\/(\d+)\/new-mission$/, (m) => newMissionView(Number(m[1]))],
  [/^#\/missions\/(\d+)$/, (m) => missionView(Number(m[1]))],
  [/^#\/missions\/(\d+)\/policies\/(\d+)$/, (m) => policyView(Number(m[2]), Number(m[1]))],
  [/^#\/policies\/(\d+)$/, (m) => policyView(Number(m[1]), null)],
  [/^#\/executions\/(\d+)$/, (m) => liveView(Number(m[1]))],
  [/^#\/lake-studies$/, () => studiesView()],
  [/^#\/lake-studies\/(\d+)$/, (m) => studyView(Number(m[1]))],
  [/^#\/lake-studies\/(\d+)\/policies\/(\d+)$/, (m) => policyView(Number(m[2]), null, Number(m[1]))],
];

let leaving = null; // what the current view must stop (timers, sockets) when we move on

async function whoAmI() {
  const badge = document.getElementById("role");
  try {
    const me = await api.get("/v1/me");
    session.role = me.role;
    session.boat = me.boat;
  } catch (error) {
    session.role = null;
    if (error.status !== 401) toast(error.message);
  }
  badge.textContent = session.role || "no token";
  document.body.dataset.role = session.role || "none";
}

async function route() {
  if (leaving) leaving();
  leaving = null;
  lakeMap.clearAll();
  crumbs();
  const panel = document.getElementById("panel");
  if (!session.role) {
    show(
      panel,
      h("h2", {}, "Sign in"),
      h("p", {}, "This server needs an API token. Ask its administrator for one (",
        h("code", {}, "voyageur server token create --name you --role planner"), ") and paste it above."),
    );
    return;
  }
  for (const [pattern, view] of ROUTES) {
    const match = location.hash.match(pattern);
    if (match) {
      try {
        leaving = (await view(match)) || null;
      } catch (error) {
        show(panel, h("h2", {}, "Something went wrong"), h("div", { class: "error" }, error.message));
      }
      return;
    }
  }
  show(panel, h("h2", {}, "Not found"), h("p", {}, h("a", { href: "#/" }, "Back to the areas")));
}

async function start() {
  // A link may carry a token (`voyageur demo --serve` prints one): keep it, drop it from view.
  const linked = new URLSearchParams(location.search).get("token");
  if (linked) {
    api.setToken(linked);
    history.replaceState(null, "", location.pathname + location.hash);
  }
  session.config = await api.get("/v1/config");
  lakeMap.init(document.getElementById("map"), session.config);
  const form = document.getElementById("login");
  const input = document.getElementById("token");
  input.value = api.token;
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    api.setToken(input.value);
    await whoAmI();
    if (session.role) toast(`signed in as ${session.role}`);
    else if (input.value) toast("the server does not know this token");
    route();
  });
  await whoAmI();
  window.addEventListener("hashchange", route);
  await route();
  document.body.dataset.ready = "true";
}

// A handle for the console and for the browser tests (map coordinates <-> screen points).
window.voyageur = { api, lakeMap, session };
start();

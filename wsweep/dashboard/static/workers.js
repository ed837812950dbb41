// The workers page: the workers alive (as the coordinator sees their liveliness tokens) and the jobs in hand.
import { el, subscribe } from "./common.js";

subscribe((status) => {
  const names = status.workers;
  document.getElementById("workers-summary").textContent = names.length
    ? `${names.length} workers alive`
    : "No workers alive (a dashboard reading a store file with --db sees none: only a coordinator knows them).";
  document.getElementById("workers").replaceChildren(...names.map((name) => el("li", {}, el("code", {}, name))));
  const running = status.sweeps.filter((s) => s.state === "running");
  document.querySelector("#running tbody").replaceChildren(...running.map((s) => el("tr", {},
    el("td", { class: "text" }, el("a", { href: `/sweeps/${s.id}` }, `${s.id} ${s.name}`)),
    el("td", {}, String(s.counts.leased)),
    el("td", {}, String(s.counts.queued)),
    el("td", {}, s.rate === null ? "-" : `${s.rate.toFixed(1)} jobs/s`),
  )));
  const counters = Object.entries(status.counters);
  document.getElementById("counters").textContent =
    counters.length ? counters.map(([k, v]) => `${k} ${v}`).join(", ") : "none";
});

// The sweeps page: every sweep with its live progress.
import { el, duration, lastLine, progressText, setBar, subscribe } from "./common.js";

const body = document.querySelector("#sweeps tbody");

function row(sweep) {
  const bar = el("div", { class: "bar" }, el("div"));
  setBar(bar, sweep);
  return el("tr", { "data-sweep": sweep.id },
    el("td", {}, el("a", { href: `/sweeps/${sweep.id}` }, String(sweep.id))),
    el("td", { class: "text" }, el("a", { href: `/sweeps/${sweep.id}` }, sweep.name)),
    el("td", { class: "text" }, sweep.kind),
    el("td", { class: sweep.error ? "error-text" : "text", title: sweep.error },
      sweep.error ? `${sweep.state}: ${lastLine(sweep.error)}` : sweep.state),
    el("td", { class: "text" }, bar, el("div", { class: "muted progress" }, progressText(sweep))),
    el("td", {}, sweep.rate === null ? "-" : sweep.rate.toFixed(1)),
    el("td", {}, sweep.kind === "ga" ? "-" : duration(sweep.eta)),
    el("td", {}, String(sweep.counts.failed)),
    el("td", {}, new Date(sweep.created * 1000).toLocaleString()),
  );
}

subscribe((status) => {
  const sweeps = [...status.sweeps].reverse(); // newest first
  body.replaceChildren(...sweeps.map(row));
  document.getElementById("empty").hidden = sweeps.length > 0;
  const running = sweeps.filter((s) => s.state === "running").length;
  document.getElementById("summary").textContent =
    `${sweeps.length} sweeps, ${running} running · workers alive: ${status.workers.length}`;
});

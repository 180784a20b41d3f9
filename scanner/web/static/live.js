// The machine page's live view: server-sent events from /machine/events (EventSource reconnects by itself).
(function () {
  const $ = (id) => document.getElementById(id);
  let lastStep = null;
  function show(s) {
    document.getElementById("status").className = "status state-" + s.state;
    $("state").textContent = s.state;
    $("words").textContent = s.words;
    $("fill").style.width = s.progress_pct + "%";
    $("progress").textContent = s.progress_pct + " %";
    $("seq").textContent = "scan " + s.scan_seq;
    $("step").textContent = s.step ? `step ${s.step} of ${s.steps}, ${s.theta_deg}°` : "";
    $("fault").hidden = !s.fault;
    $("fault-what").textContent = s.fault_what;
    $("fault-todo").textContent = s.fault_todo;
    $("fault-detail").textContent = s.fault_detail;
    $("result-link").hidden = !s.result;
    if (s.result) $("result-a").href = "/results/" + encodeURIComponent(s.result);
    if (s.step !== lastStep) {  // a new step's frames: reload each camera's picture
      lastStep = s.step;
      for (const img of document.querySelectorAll("img.frame")) {
        img.classList.remove("none");
        img.src = `/machine/frame/${img.dataset.camera}.png?step=${s.scan_seq}-${s.step}`;
      }
    }
    document.body.dataset.sentS = s.sent_s;  // the browser tests' latency probe
    document.body.dataset.state = s.state;
  }
  const es = new EventSource("/machine/events");
  es.addEventListener("state", (e) => { $("link").textContent = "live"; $("link").className = "link"; show(JSON.parse(e.data)); });
  es.onerror = () => { $("link").textContent = "connection lost, retrying…"; $("link").className = "link lost"; };
})();

// SimView page: choose or take a photo, ask the service which instance it shows, show the
// top three with their stored crops and the floor-plan map. Plain JS, no dependencies.
"use strict";

(function () {
  const API = "/v1";
  const SHOWN = 3; // instances listed in the answer

  const $ = (id) => document.getElementById(id);
  const form = $("ask-form");
  const homeSelect = $("home");
  const oneHome = $("one-home");
  const photo = $("photo");
  const drop = $("drop");
  const preview = $("preview");
  const askButton = $("ask");
  const statusLine = $("status");
  const errorBox = $("error");
  const answerBox = $("answer");
  const unsureBox = $("unsure");
  const summary = $("summary");
  const ranking = $("ranking");
  const mapBox = $("map");
  const mapImg = $("map-img");
  const mapCaption = $("map-caption");
  const mapError = $("map-error");

  let chosen = null; // the File to send
  let previewUrl = null;
  let busy = false;

  function el(tag, attrs, ...children) {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k === "class") node.className = v;
      else if (k === "text") node.textContent = v;
      else node.setAttribute(k, v);
    }
    for (const c of children) node.append(c);
    return node;
  }

  function showError(message) {
    errorBox.textContent = message;
    errorBox.hidden = false;
    statusLine.textContent = "";
  }

  function clearError() {
    errorBox.hidden = true;
    errorBox.textContent = "";
  }

  function setBusy(on) {
    busy = on;
    askButton.disabled = on || !chosen || !homeSelect.value;
    document.body.setAttribute("aria-busy", on ? "true" : "false");
  }

  // The service answers errors as {"error": "<one clear line>"}; anything else gets a fallback.
  async function errorMessage(resp) {
    let text = "";
    try {
      text = await resp.text();
      const body = JSON.parse(text);
      if (body && typeof body.error === "string") return body.error;
      if (body && typeof body.detail === "string") return body.detail;
    } catch (_) {
      /* not JSON */
    }
    const reason = resp.statusText ? ` ${resp.statusText}` : "";
    return `The server answered ${resp.status}${reason}.` + (text ? ` ${text.slice(0, 200)}` : "");
  }

  async function getJson(url) {
    let resp;
    try {
      resp = await fetch(url, { headers: { Accept: "application/json" } });
    } catch (_) {
      throw new Error("Could not reach the SimView server. Is it still running?");
    }
    if (!resp.ok) throw new Error(await errorMessage(resp));
    return resp.json();
  }

  async function loadHomes() {
    try {
      const data = await getJson(`${API}/homes`);
      const homes = data.homes || [];
      homeSelect.textContent = "";
      if (homes.length === 0) {
        showError("This server has no homes to search.");
        homeSelect.append(el("option", { value: "", text: "No homes" }));
        return;
      }
      for (const h of homes) {
        const label = `${h.name} (${h.instances} objects, ${h.encoder})`;
        homeSelect.append(el("option", { value: h.name, text: label }));
      }
      if (homes.length === 1) {
        // Nothing to choose: say which home it is, keep the select for the form's value.
        homeSelect.hidden = true;
        homeSelect.previousElementSibling.hidden = true;
        oneHome.textContent = `Home: ${homes[0].name} (${homes[0].instances} objects)`;
        oneHome.hidden = false;
      } else {
        homeSelect.disabled = false;
      }
      setBusy(false);
    } catch (e) {
      showError(`Could not load the homes: ${e.message}`);
    }
  }

  function choose(file) {
    if (!file) return;
    chosen = file;
    clearError();
    if (previewUrl) URL.revokeObjectURL(previewUrl);
    previewUrl = null;
    if (file.type.startsWith("image/")) {
      previewUrl = URL.createObjectURL(file);
      preview.src = previewUrl;
      preview.hidden = false;
    } else {
      preview.hidden = true;
      preview.removeAttribute("src");
    }
    setBusy(false);
    ask();
  }

  function fmt(x, digits) {
    return Number.isFinite(x) ? x.toFixed(digits) : "–";
  }

  function where(p) {
    return Array.isArray(p) ? `x ${fmt(p[0], 2)} m, z ${fmt(p[2], 2)} m` : "unknown";
  }

  function instanceName(r) {
    return `${r.category} (instance ${r.instance_id})`;
  }

  // One entry per instance, best first (the ranking already is, this only guards it).
  function topInstances(rows) {
    const seen = new Set();
    const out = [];
    for (const r of rows || []) {
      if (seen.has(r.instance_id)) continue;
      seen.add(r.instance_id);
      out.push(r);
      if (out.length === SHOWN) break;
    }
    return out;
  }

  function mapUrlFor(answer, instanceId) {
    const url = new URL(answer.map_url, window.location.href);
    url.searchParams.set("highlight", String(instanceId));
    return url.pathname + url.search;
  }

  function showMap(answer, row) {
    mapError.hidden = true;
    mapImg.hidden = false;
    mapImg.src = mapUrlFor(answer, row.instance_id);
    mapImg.alt = `Floor plan with ${instanceName(row)} highlighted` +
      (row.instance_id === answer.instance_id ? " and its navigation goal marked" : "");
    mapCaption.textContent = `Highlighted: ${instanceName(row)}.` +
      (row.instance_id === answer.instance_id && answer.goal
        ? ` The marked goal (${where(answer.goal)}) is where a robot stands to see it.`
        : "");
    mapBox.hidden = false;
  }

  function renderAnswer(answer) {
    const rows = topInstances(answer.ranking);
    const best = rows[0] || {
      instance_id: answer.instance_id,
      category: answer.category,
      score: answer.score,
    };

    summary.textContent = "";
    const absent = answer.found === false;
    summary.append(
      absent
        ? "Not in this home as far as I know — closest: "
        : answer.unsure ? "Best guess: " : "It is the ",
      el("strong", { id: "answer-name", text: instanceName(best) }),
      `, score ${fmt(answer.score, 3)}`,
      answer.calibrated
        ? el("span", { id: "confidence", text: `, confidence ${fmt(answer.confidence, 2)}` })
        : el("span", { id: "confidence", text: " (confidence uncalibrated)" }),
      ".",
    );
    summary.dataset.found = absent ? "false" : "true";
    if (answer.position) summary.append(` It is at ${where(answer.position)}.`);
    if (answer.goal) summary.append(` Navigation goal: ${where(answer.goal)}.`);

    if (answer.unsure && rows.length > 1) {
      const alike = rows.slice(0, 2).map(instanceName).join(" and ");
      unsureBox.textContent =
        `Not sure — these look alike: ${alike} ` +
        `(scores differ by only ${fmt(answer.margin, 3)}). ` +
        "A photo from another angle, or closer, may tell them apart.";
      unsureBox.hidden = false;
    } else if (answer.unsure) {
      unsureBox.textContent = "Not sure — the match is weak. Try another photo.";
      unsureBox.hidden = false;
    } else {
      unsureBox.hidden = true;
      unsureBox.textContent = "";
    }

    ranking.textContent = "";
    rows.forEach((r, i) => {
      const crop = r.crop_url
        ? el("img", { src: r.crop_url, alt: `Stored view of ${instanceName(r)}`, loading: "lazy" })
        : el("div", { class: "nocrop", text: "no image" });
      const pct = Math.max(0, Math.min(1, r.score)) * 100;
      const bar = el("div", { class: "bar", "aria-hidden": "true" }, el("span"));
      bar.firstChild.style.width = `${pct.toFixed(0)}%`;
      const button = el("button", {
        type: "button",
        class: "button small",
        text: "Show on map",
        "aria-label": `Show ${instanceName(r)} on the map`,
      });
      button.addEventListener("click", () => showMap(answer, r));
      const info = el(
        "div",
        {},
        el(
          "div",
          { class: "name" },
          el("span", { class: "rank", text: `${i + 1}. ` }),
          instanceName(r),
        ),
        el("div", { class: "score", text: `score ${fmt(r.score, 3)}` }),
        bar,
        button,
      );
      const item = el("li", { class: i === 0 ? "best" : "", "data-instance": String(r.instance_id) });
      item.append(crop, info);
      ranking.append(item);
    });

    answerBox.hidden = false;
    showMap(answer, best);
    // move focus (and, on a phone, the view) to the answer: where a person looks next
    $("answer-title").focus();
    statusLine.textContent = `Answered in ${fmt(answer.seconds * 1000, 0)} ms.`;
  }

  async function ask() {
    if (busy || !chosen) return;
    const home = homeSelect.value;
    if (!home) {
      showError("Choose a home first.");
      return;
    }
    clearError();
    setBusy(true);
    statusLine.textContent = `Looking in ${home}…`;
    const body = new FormData();
    body.append("image", chosen, chosen.name || "photo");
    const url = `${API}/homes/${encodeURIComponent(home)}/query?top_k=${SHOWN}`;
    try {
      let resp;
      try {
        resp = await fetch(url, { method: "POST", body, headers: { Accept: "application/json" } });
      } catch (_) {
        throw new Error("Could not reach the SimView server. Is it still running?");
      }
      if (!resp.ok) throw new Error(await errorMessage(resp));
      renderAnswer(await resp.json());
    } catch (e) {
      answerBox.hidden = true;
      mapBox.hidden = true;
      showError(`Could not answer: ${e.message}`);
    } finally {
      setBusy(false);
      // finished queries, answered or not (lets a test or a script wait for the outcome)
      document.body.dataset.queries = String(Number(document.body.dataset.queries || 0) + 1);
    }
  }

  form.addEventListener("submit", (ev) => {
    ev.preventDefault();
    ask();
  });
  photo.addEventListener("change", () => {
    choose(photo.files[0]);
    photo.value = ""; // so that choosing the same photo again asks again
  });
  preview.addEventListener("error", () => {
    preview.hidden = true; // not an image the browser can show; the server will say why
  });
  homeSelect.addEventListener("change", () => {
    setBusy(false);
    if (chosen) ask();
  });

  // Drag and drop onto the photo area (or anywhere on the page, so a near miss still works).
  for (const name of ["dragenter", "dragover"]) {
    document.addEventListener(name, (ev) => {
      ev.preventDefault();
      drop.classList.add("over");
    });
  }
  for (const name of ["dragleave", "dragend"]) {
    document.addEventListener(name, (ev) => {
      if (ev.target === document.documentElement || !ev.relatedTarget) drop.classList.remove("over");
    });
  }
  document.addEventListener("drop", (ev) => {
    ev.preventDefault();
    drop.classList.remove("over");
    const files = ev.dataTransfer && ev.dataTransfer.files;
    if (files && files.length) choose(files[0]);
  });

  mapImg.addEventListener("error", () => {
    if (!mapImg.getAttribute("src")) return;
    mapImg.hidden = true;
    mapError.hidden = false;
  });

  loadHomes();
})();

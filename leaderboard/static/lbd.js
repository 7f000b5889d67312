// lbd-eval pages: progressive enhancement only. Without this script every page still shows its
// data; the script adds sorting and instant search on tables, and live updates while evaluations
// run. No build step, no dependencies.
"use strict";

(function () {
  // ---------------------------------------------------------------- sorting
  const MISSING = new Set(["", "—", "-", "∞"]);

  function numericKey(text) {
    const t = text.trim();
    if (MISSING.has(t)) return Infinity; // missing and NaN scores rank last, as on the server
    const v = parseFloat(t.replace("−", "-").replace(/[^0-9eE.+-]/g, ""));
    return Number.isNaN(v) ? Infinity : v;
  }

  function cellText(row, index) {
    const cell = row.cells[index];
    return cell ? cell.textContent : "";
  }

  function sortTable(table, column, descending) {
    const body = table.tBodies[0];
    if (!body) return;
    const header = table.tHead.rows[0].cells[column];
    const keyColumn = header.dataset.sortColumn ? Number(header.dataset.sortColumn) : column;
    const numeric = table.tHead.rows[0].cells[keyColumn].dataset.type === "num";
    const rows = Array.from(body.rows);
    const keyed = rows.map((row, i) => {
      const text = cellText(row, keyColumn);
      return { row, i, key: numeric ? numericKey(text) : text.trim().toLocaleLowerCase() };
    });
    const sign = descending ? -1 : 1;
    keyed.sort((a, b) => {
      if (a.key < b.key) return -sign;
      if (a.key > b.key) return sign;
      return a.i - b.i; // stable: ties keep their rank order
    });
    const fragment = document.createDocumentFragment();
    for (const k of keyed) fragment.appendChild(k.row);
    body.appendChild(fragment);
    for (const th of table.tHead.rows[0].cells) th.removeAttribute("aria-sort");
    header.setAttribute("aria-sort", descending ? "descending" : "ascending");
    table.dataset.sortedBy = String(column);
    table.dataset.sortedDesc = descending ? "1" : "0";
  }

  function enhanceSortable(table) {
    if (table.dataset.enhanced) return;
    table.dataset.enhanced = "1";
    const headers = table.tHead ? table.tHead.rows[0].cells : [];
    Array.from(headers).forEach((th, column) => {
      const button = document.createElement("button");
      button.type = "button";
      button.className = "sort";
      button.textContent = th.textContent;
      button.title = "Sort by " + th.textContent.trim();
      th.textContent = "";
      th.appendChild(button);
      button.addEventListener("click", () => {
        const same = table.dataset.sortedBy === String(column);
        sortTable(table, column, same ? table.dataset.sortedDesc !== "1" : false);
      });
    });
  }

  // ---------------------------------------------------------------- search
  function applyFilter(input) {
    const table = document.getElementById(input.dataset.filter);
    if (!table || !table.tBodies[0]) return;
    const needle = input.value.trim().toLocaleLowerCase();
    let shown = 0;
    const rows = table.tBodies[0].rows;
    for (const row of rows) {
      const match = !needle || cellText(row, 1).toLocaleLowerCase().includes(needle);
      row.hidden = !match;
      if (match) shown += 1;
    }
    const count = document.getElementById(table.id + "-count");
    if (count) {
      const total = count.dataset.total || String(rows.length);
      count.textContent = shown + " of " + total + (total === "1" ? " team" : " teams");
    }
  }

  function rememberQuery(input) {
    // Keep the query in the address, so a reload or a shared link shows the same rows.
    const url = new URL(window.location.href);
    if (input.value.trim()) url.searchParams.set("q", input.value.trim());
    else url.searchParams.delete("q");
    history.replaceState(null, "", url);
  }

  // The page without ?q=: every row, for the script to filter (live updates fetch this too).
  function wholePage() {
    const url = new URL(window.location.href);
    url.searchParams.delete("q");
    return url.href;
  }

  function enhanceFilter(input) {
    if (input.dataset.enhanced) return;
    input.dataset.enhanced = "1";
    // A page opened with ?q= holds only the rows the server matched (data-served). When the
    // query stops narrowing that one, fetch the whole board once (no reload) and filter here.
    input.dataset.served = input.defaultValue.trim().toLocaleLowerCase();
    function update() {
      rememberQuery(input);
      const needle = input.value.trim().toLocaleLowerCase();
      const served = input.dataset.served || "";
      if (served && !needle.includes(served)) {
        input.dataset.served = "";
        swapParts(wholePage()).catch(() => window.location.reload());
        return;
      }
      applyFilter(input);
    }
    input.addEventListener("input", update);
    if (input.form) {
      input.form.addEventListener("submit", (event) => {
        event.preventDefault(); // filter in place, no reload
        update();
      });
    }
  }

  // ---------------------------------------------------------------- upload picker
  // The file chooser offers the chosen phase's file types (the form accepts every track's).
  function enhanceAcceptPicker(select) {
    if (select.dataset.enhanced) return;
    select.dataset.enhanced = "1";
    const input = document.getElementById(select.dataset.acceptFor);
    if (!input) return;
    const update = () => {
      const option = select.selectedOptions[0];
      if (option && option.dataset.accept) input.accept = option.dataset.accept;
    };
    select.addEventListener("change", update);
    update();
  }

  function enhance(root) {
    root.querySelectorAll("table[data-sortable]").forEach(enhanceSortable);
    root.querySelectorAll("input[data-filter]").forEach(enhanceFilter);
    root.querySelectorAll("select[data-accept-for]").forEach(enhanceAcceptPicker);
  }

  // ---------------------------------------------------------------- live updates
  function reapplyState(state) {
    for (const [id, s] of Object.entries(state.sorts)) {
      const table = document.getElementById(id);
      if (table) sortTable(table, s.column, s.desc);
    }
    document.querySelectorAll("input[data-filter]").forEach((input) => {
      if (input.value.trim()) applyFilter(input);
    });
  }

  function captureState() {
    const sorts = {};
    document.querySelectorAll("table[data-sortable][data-sorted-by]").forEach((table) => {
      if (table.id) {
        sorts[table.id] = {
          column: Number(table.dataset.sortedBy),
          desc: table.dataset.sortedDesc === "1",
        };
      }
    });
    return { sorts };
  }

  // Replace the page's live parts with those of ``url`` (the whole page: filtering stays here).
  async function swapParts(url) {
    const response = await fetch(url, { headers: { Accept: "text/html" } });
    if (!response.ok) throw new Error(String(response.status));
    const doc = new DOMParser().parseFromString(await response.text(), "text/html");
    const state = captureState();
    document.querySelectorAll("[data-live-part]").forEach((part) => {
      const fresh = doc.getElementById(part.id);
      if (fresh) {
        part.replaceWith(fresh);
        enhance(fresh);
      }
    });
    document.querySelectorAll("input[data-filter]").forEach((input) => {
      input.dataset.served = "";
    });
    reapplyState(state);
  }

  function updateProgress(status) {
    const bar = document.querySelector("progress[data-live-progress]");
    if (!bar || status.total == null) return;
    bar.max = Math.max(1, status.total);
    bar.value = status.done || 0;
    const text = document.getElementById(bar.dataset.liveProgress);
    if (text && status.label) text.textContent = status.label;
  }

  // While evaluations are queued or running the page polls every data-live-period ms; when
  // nothing is running it keeps polling slowly (IDLE_MS), so a page left open notices new work.
  const IDLE_MS = 15000;

  function startLive(main) {
    const url = main.dataset.liveUrl;
    let version = main.dataset.liveVersion || "";
    if (!url) return;
    const period = Number(main.dataset.livePeriod || "2000");
    let active = Number(main.dataset.liveActive || "0") > 0;
    async function tick() {
      let status;
      try {
        const response = await fetch(url, { headers: { Accept: "application/json" } });
        if (!response.ok) throw new Error(String(response.status));
        status = await response.json();
      } catch (err) {
        window.setTimeout(tick, IDLE_MS); // transient: back off, keep trying
        return;
      }
      updateProgress(status);
      if (status.version !== version) {
        version = status.version;
        if (status.reload) {
          window.location.reload();
          return;
        }
        try {
          await swapParts(wholePage());
        } catch (err) {
          /* keep the old content; try again next tick */
        }
      }
      active = status.active > 0;
      main.dataset.liveActive = active ? "1" : "0";
      window.setTimeout(tick, active ? period : IDLE_MS);
    }
    window.setTimeout(tick, active ? period : IDLE_MS);
  }

  document.addEventListener("DOMContentLoaded", () => {
    enhance(document);
    document.querySelectorAll("input[data-filter]").forEach((input) => {
      if (input.value.trim()) applyFilter(input);
    });
    const main = document.querySelector("main[data-live-url]");
    if (main) startLive(main);
  });
})();

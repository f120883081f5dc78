/* Sorting and row details for the leaderboard page (placebench/site). The page is complete without this
 * script: it only adds sort buttons to the column headers (aria-sort says the order; numbers sort as numbers,
 * undefined values last in either direction; the rank column is renumbered) and a toggle to every row that
 * unfolds its details (hidden in the HTML; leaderboard-noscript.css shows them all when scripts are off).
 * No request, no dependency. */
(function () {
  "use strict";

  function cells(row) { return Array.prototype.slice.call(row.cells); }

  function key(cell, numeric) {
    var raw = cell.getAttribute("data-value");
    if (raw === null || raw === "") { return null; }
    if (!numeric) { return raw; }
    var n = Number(raw);
    return isNaN(n) ? null : n;
  }

  function compare(a, b, numeric) {
    if (numeric) { return a < b ? -1 : (a > b ? 1 : 0); }
    return a.localeCompare(b, undefined, { numeric: true, sensitivity: "base" });
  }

  function sortBy(table, th, direction) {
    var headers = cells(table.tHead.rows[0]);
    var index = headers.indexOf(th);
    var numeric = th.getAttribute("data-type") === "number";
    var bodies = Array.prototype.slice.call(table.tBodies).map(function (body, i) {
      return { body: body, key: key(body.rows[0].cells[index], numeric), i: i };
    });
    bodies.sort(function (x, y) {
      if (x.key === null || y.key === null) {  // undefined last, whichever the direction
        return (x.key === null) - (y.key === null) || x.i - y.i;
      }
      var c = compare(x.key, y.key, numeric);
      return (direction === "ascending" ? c : -c) || x.i - y.i;
    });
    bodies.forEach(function (b) { table.appendChild(b.body); });
    headers.forEach(function (h) { if (h !== th) { h.removeAttribute("aria-sort"); } });
    th.setAttribute("aria-sort", direction);
    var rank = headers.findIndex(function (h) { return h.getAttribute("data-column") === "rank"; });
    if (rank >= 0) {
      bodies.forEach(function (b, position) {
        var cell = b.body.rows[0].cells[rank];
        cell.textContent = String(position + 1);
        cell.setAttribute("data-value", String(position + 1));
      });
    }
    var state = table.caption && table.caption.querySelector(".sort-state");
    if (state) { state.textContent = th.getAttribute("data-column") + ", " + direction; }
  }

  function addSortButtons(table) {
    cells(table.tHead.rows[0]).forEach(function (th) {
      var button = document.createElement("button");
      button.type = "button";
      button.className = "sort";
      while (th.firstChild) { button.appendChild(th.firstChild); }
      th.appendChild(button);
      button.addEventListener("click", function () {
        var now = th.getAttribute("aria-sort");
        var next = now === "ascending" ? "descending" : (now === "descending" ? "ascending" : th.getAttribute("data-first"));
        sortBy(table, th, next || "ascending");
      });
    });
  }

  function addToggles(table) {
    Array.prototype.forEach.call(table.tBodies, function (body) {
      var main = body.rows[0];
      var details = body.rows[1];
      if (!main || !details) { return; }
      var head = main.querySelector("th[scope=row]") || main.cells[0];
      var button = document.createElement("button");
      button.type = "button";
      button.className = "expand";
      button.setAttribute("aria-controls", details.id);
      button.setAttribute("aria-label", "details of " + (body.getAttribute("data-label") || "this row"));
      function show(open) {
        details.hidden = !open;
        button.setAttribute("aria-expanded", open ? "true" : "false");
        button.textContent = open ? "\u2212" : "+";
      }
      button.addEventListener("click", function () { show(details.hidden); });
      show(false);
      head.insertBefore(document.createTextNode(" "), head.firstChild);
      head.insertBefore(button, head.firstChild);
    });
  }

  function setUp() {
    Array.prototype.forEach.call(document.querySelectorAll("table.leaderboard"), function (table) {
      addSortButtons(table);
      addToggles(table);
    });
  }

  if (document.readyState === "loading") {
    document.addEventListener("DOMContentLoaded", setUp);
  } else {
    setUp();
  }
}());

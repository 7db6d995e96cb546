/* satcompass console: palette switch, live heading (rose + readouts), device monitors.
 *
 * One EventSource per page, opened by htmx's SSE extension (hx-ext="sse" sse-connect=...).
 * The "heading" events (JSON, up to 10 Hz) reach this module through htmx's htmx:sseMessage
 * event; they update the rose and the readouts in place (attributes and text only, at most
 * once per animation frame). HTML fragments (status, proposal, alarms, ...) are swapped by
 * htmx itself. No inline script or style anywhere: the page runs under script-src 'self'.
 */
(function () {
  'use strict';

  var root = document.documentElement;
  var PALETTES = ['day', 'dusk', 'night'];
  var MODE_WORDS = { A: 'satellite-verified', E: 'stale/estimated', M: 'manual', V: 'no heading' };
  var units = root.getAttribute('data-units') === 'mil' ? 'mil' : 'deg';

  // ------------------------------------------------------------------ palette
  function setPalette(p) {
    if (PALETTES.indexOf(p) < 0) return;
    PALETTES.forEach(function (q) { root.classList.remove('palette-' + q); });
    root.classList.add('palette-' + p);
    document.cookie = 'palette=' + p + '; path=/; max-age=31536000; samesite=strict';
    try { window.localStorage.setItem('satcompass.palette', p); } catch (e) { /* private mode */ }
    var meta = document.querySelector('meta[name="color-scheme"]');
    if (meta) meta.setAttribute('content', p === 'day' ? 'light' : 'dark');
    document.querySelectorAll('a.palette-choice').forEach(function (a) {
      if (a.getAttribute('data-palette') === p) a.setAttribute('aria-current', 'true');
      else a.removeAttribute('aria-current');
    });
  }

  document.addEventListener('click', function (e) {
    var a = e.target && e.target.closest ? e.target.closest('a.palette-choice') : null;
    if (!a) return;
    e.preventDefault();
    setPalette(a.getAttribute('data-palette'));
  });

  // ------------------------------------------------------------------ formatting
  function finite(v) { return typeof v === 'number' && isFinite(v); }
  function bearing(v) {
    if (!finite(v)) return '—';
    v = ((v % 360) + 360) % 360;
    if (units === 'mil') {
      var m = Math.round(v * 6400 / 360) % 6400;
      return ('000' + m).slice(-4) + ' mil';
    }
    var s = v.toFixed(1);
    while (s.length < 5) s = '0' + s;
    return s + '°';
  }
  function signed(v) {
    if (!finite(v)) return '—';
    if (units === 'mil') {
      var m = (v * 6400 / 360).toFixed(0);
      return (m.charAt(0) === '-' ? '' : '+') + m + ' mil';
    }
    var s = v.toFixed(1);
    return (s.charAt(0) === '-' ? '' : '+') + s + '°';
  }
  function age(v) {
    if (!finite(v)) return '—';
    if (v < 10) return v.toFixed(1) + ' s';
    if (v < 3600) return v.toFixed(0) + ' s';
    return (v / 3600).toFixed(1) + ' h';
  }

  // ------------------------------------------------------------------ live page
  function byId(id) { return document.getElementById(id); }
  function setText(el, text) { if (el && el.textContent !== text) el.textContent = text; }
  function rotate(el, deg) {
    if (!el) return;
    var hidden = !finite(deg);
    el.classList.toggle('is-hidden', hidden);
    if (!hidden) el.setAttribute('transform', 'rotate(' + (((deg % 360) + 360) % 360).toFixed(2) + ')');
  }

  var latest = null;
  var latestAt = 0; // performance.now() when `latest` arrived
  var pending = false;
  var lastHeadingAt = 0;
  var stamps = [];
  var track = { ref: null, rel: null };

  function readTrack() {
    var d = byId('status-data');
    if (!d) return;
    var ref = parseFloat(d.getAttribute('data-ref-az'));
    var rel = parseFloat(d.getAttribute('data-pointing-az'));
    track.ref = isFinite(ref) ? ref : null;
    track.rel = isFinite(rel) ? rel : null;
  }

  function paint() {
    pending = false;
    var h = latest;
    if (!h) return;
    var hdg = finite(h.heading_deg) ? h.heading_deg : null;
    var raw = finite(h.heading_raw_deg) ? h.heading_raw_deg : null;
    setText(byId('ro-heading'), bearing(hdg));
    setText(byId('ro-raw'), bearing(raw));
    setText(byId('ro-correction'), signed(h.correction_deg));
    setText(byId('ro-unc'), finite(h.uncertainty_deg) ? '±' + h.uncertainty_deg.toFixed(2) + '°' : '—');
    setText(byId('ro-age'), age(ageNow()));
    setText(byId('ov-now-correction'), signed(h.correction_deg));
    var mode = MODE_WORDS[h.mode] ? h.mode : 'V';
    var badge = byId('ro-mode');
    if (badge && badge.getAttribute('data-mode') !== mode) {
      badge.setAttribute('data-mode', mode);
      badge.className = 'badge mode-' + mode;
      badge.textContent = MODE_WORDS[mode];
    }
    setText(byId('ov-now-mode'), MODE_WORDS[mode]);
    rotate(byId('rose-heading'), hdg);
    rotate(byId('rose-raw'), raw);
    var base = hdg !== null ? hdg : raw;
    rotate(byId('rose-ref'), track.ref);
    rotate(byId('rose-pointing'),
      track.ref !== null && track.rel !== null && base !== null ? base + track.rel : NaN);
  }

  // The heading's age counts up here, not only when the server says so: a page whose server
  // went away must not go on showing "0.0 s".
  function ageNow() {
    if (!latest || !finite(latest.age_s)) return NaN;
    return latest.age_s + (performance.now() - latestAt) / 1000;
  }

  function onHeading(data) {
    try { latest = JSON.parse(data); } catch (e) { return; }
    var now = performance.now();
    lastHeadingAt = now;
    latestAt = now;
    stamps.push(now);
    while (stamps.length && stamps[0] < now - 5000) stamps.shift();
    if (!pending) { pending = true; window.requestAnimationFrame(paint); }
  }

  function setLink(state, text) {
    var el = byId('link-state');
    if (!el) return;
    el.className = 'link link-' + state;
    setText(el, text);
  }

  document.addEventListener('htmx:sseMessage', function (e) {
    var msg = e.detail;
    if (!msg) return;
    if (msg.type === 'heading') {
      onHeading(msg.data);
    } else if (msg.type === 'status') {
      readTrack();
      if (!pending) { pending = true; window.requestAnimationFrame(paint); }
    } else if (e.target && e.target.classList && e.target.classList.contains('sentences')) {
      var max = parseInt(e.target.getAttribute('data-max'), 10) || 40;
      while (e.target.children.length > max) e.target.removeChild(e.target.lastElementChild);
    }
  });
  document.addEventListener('htmx:sseOpen', function () { setLink('live', 'live'); linkUp(); });
  document.addEventListener('htmx:sseError', function () {
    setLink('down', 'reconnecting…');
    linkDown('the stream was cut');
  });
  document.addEventListener('htmx:sseMessage', function () { lastMessageAt = performance.now(); });

  // ------------------------------------------------------------------ link watch
  // The page must say within 3 s that its data is stale when the server is gone: the stream's
  // own error (a closed connection) says it at once; a server that hangs (no error, no data)
  // is caught by a health probe after 3 s of silence, which tells it from a quiet compass.
  var LOST_AFTER_MS = 3000;
  var lastMessageAt = 0;
  var lostSince = 0;
  var probing = false;

  function streamPage() { return !!document.querySelector('[sse-connect]'); }

  function clock(ms) {
    var d = new Date(Date.now() - (performance.now() - ms));
    return d.toISOString().slice(11, 19) + ' UTC';
  }

  function setControls(disabled) {
    document.querySelectorAll('main form button, main form input, main form select, main form textarea')
      .forEach(function (el) {
        if (disabled && !el.disabled) { el.disabled = true; el.setAttribute('data-link-disabled', '1'); }
        if (!disabled && el.getAttribute('data-link-disabled')) {
          el.disabled = false; el.removeAttribute('data-link-disabled');
        }
      });
  }

  function showLost() {
    var b = byId('link-lost');
    if (!b || !lostSince) return;
    var a = ageNow();
    var text = 'Link to the server lost at ' + clock(lostSince) + '. ' +
      (finite(a) ? 'The heading shown is ' + age(a) + ' old and is not being updated. ' : '') +
      'Actions are disabled until the link is back. Reconnecting…';
    setText(b, text);
    b.hidden = false;
  }

  function linkDown(why) {
    if (!streamPage()) return;
    if (!lostSince) lostSince = performance.now();
    document.body.classList.add('link-lost');
    document.body.setAttribute('data-link', 'lost');
    setControls(true);
    showLost();
  }

  function linkUp() {
    lastMessageAt = performance.now();
    if (!lostSince) return;
    lostSince = 0;
    document.body.classList.remove('link-lost');
    document.body.setAttribute('data-link', 'live');
    setControls(false);
    var b = byId('link-lost');
    if (b) b.hidden = true;
  }

  function probe() {
    if (probing) return;
    probing = true;
    var ctl = new AbortController();
    var t = window.setTimeout(function () { ctl.abort(); }, 1500);
    fetch('/api/v1/healthz', { cache: 'no-store', signal: ctl.signal })
      .then(function (r) { if (!r.ok) throw new Error(String(r.status)); })
      .then(function () { if (lostSince && lastMessageAt > lostSince) linkUp(); })
      .catch(function () { linkDown('no answer'); })
      .finally(function () { window.clearTimeout(t); probing = false; });
  }

  function linkWatch() {
    if (!streamPage()) return;
    var now = performance.now();
    if (lastMessageAt && now - lastMessageAt > LOST_AFTER_MS) probe();
    if (lostSince) showLost();
    var a = byId('ro-age');
    if (a && latest) setText(a, age(ageNow()));
  }

  // A flash message fades after a while (the audit keeps the record).
  var flashTimer = 0;
  document.addEventListener('htmx:afterRequest', function () {
    window.clearTimeout(flashTimer);
    flashTimer = window.setTimeout(function () {
      var f = byId('flash');
      if (f) f.textContent = '';
    }, 8000);
  });

  // Paused monitors drop new lines before htmx swaps them in.
  var paused = false;
  document.addEventListener('htmx:sseBeforeMessage', function (e) {
    if (paused && e.target && e.target.classList && e.target.classList.contains('sentences')) {
      e.preventDefault();
    }
  });

  function watchdog() {
    if (!byId('ro-heading')) return;
    var rate = byId('rate');
    var now = performance.now();
    while (stamps.length && stamps[0] < now - 5000) stamps.shift();
    var span = stamps.length > 1 ? (stamps[stamps.length - 1] - stamps[0]) / 1000 : 0;
    var hz = span > 0 ? (stamps.length - 1) / span : 0;
    setText(rate, stamps.length > 1 ? hz.toFixed(1) + ' updates/s' : '');
    if (rate) rate.setAttribute('data-hz', hz.toFixed(2));
    var link = byId('link-state');
    if (lastHeadingAt && now - lastHeadingAt > 3000 && link && link.classList.contains('link-live')) {
      setText(link, 'live — no heading for ' + Math.round((now - lastHeadingAt) / 1000) + ' s');
      link.classList.add('link-quiet');
    } else if (link && link.classList.contains('link-quiet') && now - lastHeadingAt <= 3000) {
      link.classList.remove('link-quiet');
      setText(link, 'live');
    }
  }

  document.addEventListener('DOMContentLoaded', function () {
    readTrack();
    window.setInterval(watchdog, 1000);
    lastMessageAt = performance.now();
    window.setInterval(linkWatch, 250);
    var pause = byId('monitor-pause');
    if (pause) {
      pause.addEventListener('click', function () {
        paused = !paused;
        pause.setAttribute('aria-pressed', paused ? 'true' : 'false');
        pause.textContent = paused ? 'Resume' : 'Pause';
      });
    }
  });
})();

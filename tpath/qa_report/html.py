"""The report's two pages as HTML text: the catalogue and a part's page.

Plain HTML with the style sheet and the small scripts inline, so a page needs nothing
but the files of the report folder: its pictures, and for the 3D view the report's
plotly bundle and the part's ``view3d.js``, both loaded by relative ``<script src>`` on
demand. No page names a network address.
"""

from __future__ import annotations

import json
import math
from html import escape
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np

from ..runtime import tpath_version, utc_now
from .figures import PATH_LABELS

CSS = """
:root{--ink:#1f2933;--muted:#616e7c;--line:#e4e7eb;--bg:#f5f7fa;--card:#fff;--ok:#1b873f;--okbg:#e3f5e9;
--bad:#c62828;--badbg:#fdecea;--warn:#a15c00;--warnbg:#fff4e0;--accent:#1f5fa8}
*{box-sizing:border-box}
body{margin:0;font:14px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,"Helvetica Neue",Arial,sans-serif;
color:var(--ink);background:var(--bg)}
header.top{background:#102a43;color:#f0f4f8;padding:18px 28px 16px}
header.top h1{margin:0;font-size:20px;font-weight:600;letter-spacing:.2px}
header.top .sub{margin-top:4px;color:#bcccdc;font-size:12.5px}
header.top a{color:#9fb3c8;text-decoration:none}header.top a:hover{color:#fff}
main{padding:20px 28px 40px;max-width:1500px;margin:0 auto}
.cards{display:grid;grid-template-columns:repeat(auto-fill,minmax(138px,1fr));gap:12px;margin-bottom:18px}
.card{background:var(--card);border:1px solid var(--line);border-radius:8px;padding:10px 13px}
.card .k{color:var(--muted);font-size:11px;text-transform:uppercase;letter-spacing:.4px;white-space:nowrap;overflow:hidden;text-overflow:ellipsis}
.card .v{font-size:20px;font-weight:600;margin-top:2px;font-variant-numeric:tabular-nums}
.card .v small{font-size:12px;font-weight:400;color:var(--muted)}
.card.bad .v{color:var(--bad)}.card.ok .v{color:var(--ok)}.card.warn .v{color:var(--warn)}
.panel{background:var(--card);border:1px solid var(--line);border-radius:8px;margin-bottom:18px}
.panel>h2{font-size:15px;font-weight:600;margin:0;padding:11px 16px;border-bottom:1px solid var(--line)}
.panel>.body{padding:14px 16px}
.toolbar{display:flex;flex-wrap:wrap;gap:10px;align-items:center;padding:10px 16px;border-bottom:1px solid var(--line)}
.toolbar input,.toolbar select{font:inherit;padding:5px 9px;border:1px solid #cbd2d9;border-radius:6px;background:#fff}
.toolbar input{min-width:260px}.toolbar .count{color:var(--muted);margin-left:auto}
table{border-collapse:collapse;width:100%}
th,td{padding:6px 8px;border-bottom:1px solid var(--line);text-align:left;vertical-align:middle}
th{font-size:12px;color:var(--muted);font-weight:600;background:#fafbfc;position:sticky;top:0;z-index:1;white-space:nowrap}
th.sort{cursor:pointer;user-select:none}th.sort:hover{color:var(--ink)}
th.asc::after{content:" \\25B2";font-size:9px}th.desc::after{content:" \\25BC";font-size:9px}
td.n,th.n{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
tbody tr:hover{background:#f8fafc}
tr.failed td{background:#fffafa}
td.thumb{width:74px;padding:4px 8px}td.thumb img{width:64px;height:64px;display:block;border:1px solid var(--line);
border-radius:4px;background:#fff}
.nothumb{width:64px;height:64px;border:1px dashed #cbd2d9;border-radius:4px;display:flex;align-items:center;
justify-content:center;color:#9aa5b1;font-size:10px}
a{color:var(--accent)}td a.part{font-weight:600;text-decoration:none}td a.part:hover{text-decoration:underline}
.badge{display:inline-block;padding:1px 8px;border-radius:10px;font-size:11.5px;font-weight:600}
.badge.ok{color:var(--ok);background:var(--okbg)}.badge.failed,.badge.unreadable{color:var(--bad);background:var(--badbg)}
.badge.warn{color:var(--warn);background:var(--warnbg)}
.reason{color:var(--bad);max-width:420px}.muted{color:var(--muted)}
.over{color:var(--bad);font-weight:600}.good{color:var(--ok)}
.warnlist{margin:0;padding-left:18px;color:var(--warn)}
.small{font-size:12px}
.grid2{display:grid;grid-template-columns:repeat(auto-fit,minmax(520px,1fr));gap:16px}
figure{margin:0;background:#fff;border:1px solid var(--line);border-radius:8px;padding:10px;text-align:center}
figure img{max-width:100%;height:auto}
figure figcaption{color:var(--muted);font-size:12px;margin-top:4px;text-align:left}
.alert{border-radius:8px;padding:12px 16px;margin-bottom:18px;border:1px solid}
.alert.bad{background:var(--badbg);border-color:#f5c2c0;color:#8e1c1c}
.alert.warn{background:var(--warnbg);border-color:#f3d19e;color:#7a4500}
dl.kv{display:grid;grid-template-columns:max-content 1fr;gap:4px 18px;margin:0}
dl.kv dt{color:var(--muted)}dl.kv dd{margin:0;word-break:break-all;font-variant-numeric:tabular-nums}
code,pre{font-family:ui-monospace,SFMono-Regular,Menlo,Consolas,monospace;font-size:12px}
pre{background:#f8fafc;border:1px solid var(--line);border-radius:6px;padding:10px;overflow:auto;max-height:420px}
#view3d{height:620px;border:1px solid var(--line);border-radius:8px;background:#fff}
.btn{font:inherit;padding:6px 14px;border-radius:6px;border:1px solid #9fb3c8;background:#f0f4f8;cursor:pointer}
.btn:hover{background:#d9e2ec}.btn.on{background:var(--accent);color:#fff;border-color:var(--accent)}
.totals{display:flex;flex-wrap:wrap;gap:6px 28px;padding:10px 16px;border-top:1px solid var(--line);color:var(--ink)}
footer{color:var(--muted);font-size:12px;text-align:center;padding:10px}
"""

CATALOGUE_JS = """
(function(){
  var table=document.getElementById('parts'), body=table.tBodies[0];
  var rows=Array.prototype.slice.call(body.rows);
  var q=document.getElementById('q'), st=document.getElementById('status'), count=document.getElementById('count');
  function key(tr,i){var td=tr.cells[i];var v=td.getAttribute('data-v');
    if(v===null){return td.textContent.trim().toLowerCase();}var x=parseFloat(v);return isNaN(x)?null:x;}
  function apply(){var text=q.value.trim().toLowerCase(), want=st.value, shown=0;
    rows.forEach(function(tr){var ok=(!text||tr.getAttribute('data-search').indexOf(text)>=0)&&
      (want==='all'||tr.getAttribute('data-flags').split(' ').indexOf(want)>=0);
      tr.style.display=ok?'':'none';if(ok)shown++;});
    count.textContent=shown+' of '+rows.length+' parts';}
  var current=-1, dir=1;
  Array.prototype.forEach.call(table.tHead.rows[0].cells,function(th,i){
    if(!th.classList.contains('sort'))return;
    th.addEventListener('click',function(){dir=(current===i)?-dir:1;current=i;
      Array.prototype.forEach.call(table.tHead.rows[0].cells,function(h){h.classList.remove('asc','desc');});
      th.classList.add(dir>0?'asc':'desc');
      rows.sort(function(a,b){var x=key(a,i),y=key(b,i);
        if(x===null&&y===null)return 0;if(x===null)return 1;if(y===null)return -1;
        return (x<y?-1:x>y?1:0)*dir;});
      rows.forEach(function(tr){body.appendChild(tr);});});});
  q.addEventListener('input',apply);st.addEventListener('change',apply);apply();
  document.documentElement.setAttribute('data-ready','1');
})();
"""

PART_JS = """
(function(){
  var box=document.getElementById('view3d'); if(!box)return;
  var opened=false;
  function load(src,done){var s=document.createElement('script');s.src=src;s.onload=done;
    s.onerror=function(){box.textContent='could not load '+src;};document.head.appendChild(s);}
  function draw(){var tr=window.TPATH_VIEW3D.traces;
    tr.forEach(function(t,i){if(t.xyz_from){var s=tr[i+t.xyz_from];t.x=s.x;t.y=s.y;t.z=s.z;delete t.xyz_from;}});
    var layout={margin:{l:0,r:0,t:10,b:0},showlegend:true,legend:{x:0,y:1},paper_bgcolor:'#fff',
      scene:{aspectmode:'data',xaxis:{title:{text:'x, mm'}},yaxis:{title:{text:'y, mm'}},zaxis:{title:{text:'z, mm'}}}};
    Plotly.newPlot(box,tr,layout,{displaylogo:false,responsive:true,showLink:false,showSendToCloud:false});
    document.documentElement.setAttribute('data-view3d','drawn');}
  function colour(by){if(!window.Plotly||!window.TPATH_VIEW3D)return;var tr=window.TPATH_VIEW3D.traces;
    var vis=tr.map(function(t){if(t.name==='cutting, by region')return by==='region';
      if(t.name==='cutting, by B angle')return by==='b';return true;});
    Plotly.restyle(box,{visible:vis});
    document.querySelectorAll('[data-colour]').forEach(function(b){b.classList.toggle('on',b.getAttribute('data-colour')===by);});}
  function open(){if(opened)return;opened=true;box.textContent='loading the 3D view\\u2026';
    load(box.getAttribute('data-plotly'),function(){load(box.getAttribute('data-view'),function(){box.textContent='';draw();});});
    document.getElementById('open3d').style.display='none';
    document.getElementById('colour3d').style.display='';}
  document.getElementById('open3d').addEventListener('click',open);
  document.querySelectorAll('[data-colour]').forEach(function(b){b.addEventListener('click',function(){colour(b.getAttribute('data-colour'));});});
  if(location.hash==='#3d')open();
})();
"""


_SHORT = {"isoplanar_x": "iso X", "isoplanar_y": "iso Y"}


def _f(v: Any, d: int = 1, unit: str = "") -> str:
    """A number for a cell: thousands separators, ``-`` for NaN or missing."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        return "-"
    if not math.isfinite(x):
        return "-"
    s = f"{x:,.{d}f}"
    return f"{s} {unit}" if unit else s


def _dv(v: Any) -> str:
    """data-v attribute value for sorting (empty for NaN, sorted last)."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        return ""
    return repr(x) if math.isfinite(x) else ""


def _time(s: Any) -> str:
    try:
        x = float(s)
    except (TypeError, ValueError):
        return "-"
    if not math.isfinite(x):
        return "-"
    if x < 120:
        return f"{x:.1f} s"
    if x < 7200:
        return f"{x / 60:.1f} min"
    return f"{x / 3600:.2f} h"


def _pct(frac: Any) -> str:
    try:
        x = float(frac)
    except (TypeError, ValueError):
        return "-"
    return "-" if not math.isfinite(x) else f"{100 * x:+.1f} %"


def _when(iso: str) -> str:
    """``2026-01-02T03:04:05.678Z`` as ``2026-01-02 03:04 UTC``."""
    return f"{iso[:10]} {iso[11:16]} UTC" if len(iso) >= 16 and iso[10] == "T" else iso


def _doc(title: str, body: str, *, script: str = "") -> str:
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
        f"<title>{escape(title)}</title><style>{CSS}</style></head>\n<body>\n{body}\n"
        + (f"<script>{script}</script>\n" if script else "")
        + "</body></html>\n"
    )


def _card(key: str, value: str, cls: str = "") -> str:
    return f'<div class="card {cls}"><div class="k">{escape(key)}</div><div class="v">{value}</div></div>'


def _href(rel: str) -> str:
    return quote(rel, safe="/")


def _vs_h(value: float, h: float, digits: int = 3) -> str:
    """A height against h: the value, red when above h."""
    if not math.isfinite(value):
        return '<span class="muted">-</span>'
    if math.isfinite(h) and value > h:
        return f'<span class="over" title="above h = {h:g} mm">{value:.{digits}f} &gt; h</span>'
    return f'<span class="good">{value:.{digits}f}</span>'


# ---------------------------------------------------------------- catalogue


def catalogue_page(rows: list[dict[str, Any]], totals: dict[str, Any], *, run_folder: Path, n_pending: int = 0) -> str:
    """The catalogue page: cards with the totals, then one sortable, filterable row per part
    (failed parts first, then by part id)."""
    benches = sorted({k for r in rows for k in r.get("saving", {})})
    order = sorted(rows, key=lambda r: (r["status"] == "ok", r["part_id"]))
    head = (
        '<tr><th></th><th class="sort">part</th><th class="sort">status</th><th>reason / warnings</th>'
        '<th class="sort n">regions</th><th class="sort n">cut length, mm</th><th class="sort n">est. time</th>'
        + "".join(f'<th class="sort n" title="machining time the region path saves against {escape(b)}">'
                  f"saves vs {escape(PATH_LABELS.get(b, b))}</th>" for b in benches)
        + '<th class="sort n">max scallop, mm</th><th class="sort n">max gouge, mm</th><th class="sort n">h, mm</th></tr>'
    )
    body = []
    for r in order:
        flags = [r["status"]]
        if r["warnings"]:
            flags.append("warnings")
        sc, h = r["max_scallop_mm"], r["h_mm"]
        if r["status"] == "ok" and math.isfinite(sc) and math.isfinite(h) and sc > h:
            flags.append("over")
        search = " ".join([r["part_id"], r["source_path"], r["status"], r["error"], *r["warnings"]]).lower()
        link = (f'<a class="part" href="{_href(r["page"])}">{escape(r["part_id"])}</a>' if r["page"]
                else f'<span class="part">{escape(r["part_id"])}</span>')
        thumb = (f'<a href="{_href(r["page"])}"><img loading="lazy" src="{_href(r["thumb"])}" alt="" width="64" height="64"></a>'
                 if r["thumb"] else f'<div class="nothumb">{"no image" if r["status"] == "ok" else escape(r["status"])}</div>')
        notes = ""
        if r["error"]:
            notes += f'<div class="reason">{escape(r["error"])}</div>'
        if r["warnings"]:
            notes += (f'<span class="badge warn">{len(r["warnings"])} warning{"s" if len(r["warnings"]) > 1 else ""}</span> '
                      f'<span class="small muted">{escape(r["warnings"][0])}</span>')
        src = (f'<div class="small muted">{escape(r["source_path"])}</div>'
               if r["source_path"] and r["source_path"] != r["part_id"] else "")
        cells = [
            f'<td class="thumb">{thumb}</td>',
            f"<td>{link}{src}</td>",
            f'<td data-v="{0 if r["status"] != "ok" else 1}"><span class="badge {escape(r["status"])}">{escape(r["status"])}</span></td>',
            f"<td>{notes}</td>",
            f'<td class="n" data-v="{r["n_regions"] if r["n_regions"] >= 0 else ""}">{r["n_regions"] if r["n_regions"] >= 0 else "-"}</td>',
            f'<td class="n" data-v="{_dv(r["path_length_mm"])}">{_f(r["path_length_mm"])}</td>',
            f'<td class="n" data-v="{_dv(r["est_time_s"])}">{_time(r["est_time_s"])}</td>',
        ]
        for b in benches:
            g = r.get("saving", {}).get(b, math.nan)
            cls = "" if not math.isfinite(g) else (" good" if g >= 0 else " over")
            cells.append(f'<td class="n{cls}" data-v="{_dv(g)}">{_pct(g)}</td>')
        cells += [
            f'<td class="n" data-v="{_dv(sc)}">{_vs_h(sc, h)}</td>',
            f'<td class="n" data-v="{_dv(r["max_gouge_mm"])}">{_vs_h(r["max_gouge_mm"], h, 4)}</td>',
            f'<td class="n" data-v="{_dv(h)}">{_f(h, 3)}</td>',
        ]
        body.append(f'<tr class="{escape(r["status"])}" data-flags="{" ".join(flags)}" '
                    f'data-search="{escape(search)}">{"".join(cells)}</tr>')
    t = totals
    cards = [
        _card("parts", f'{t["n_parts"]}' + (f' <small>+{n_pending} pending</small>' if n_pending else "")),
        _card("ok", str(t["n_ok"]), "ok"),
        _card("failed", str(t["n_failed"]), "bad" if t["n_failed"] else ""),
        _card("with warnings", str(t["n_warned"]), "warn" if t["n_warned"] else ""),
        _card("scallop above h", str(t["n_scallop_over"]), "bad" if t["n_scallop_over"] else ""),
        _card("cut length", _f(t["cut_mm"] / 1000.0, 2, "m")),
        _card("region path time", _time(t["region_s"])),
    ]
    for b in benches:
        g = t["gain"].get(b, math.nan)
        cards.append(_card(f"saves vs {_SHORT.get(b, b)}", _pct(g), "ok" if math.isfinite(g) and g >= 0 else "bad"))
    lines = []
    for b in benches:
        if b in t["bench_s"]:
            g = t["gain"].get(b, math.nan)
            verdict = "-" if not math.isfinite(g) else (f"{100 * g:.0f} % less machining time" if g >= 0
                                                         else f"{-100 * g:.0f} % more machining time")
            lines.append(f"<span>all parts: region path <b>{t['region_s']:.0f} s</b> against {escape(b)} "
                         f"<b>{t['bench_s'][b]:.0f} s</b>: {verdict}</span>")
    page = f"""<header class="top"><h1>tpath QA report</h1>
<div class="sub">run folder <code>{escape(str(run_folder))}</code> &middot; {t['n_parts']} parts &middot;
made {escape(_when(utc_now()))} by tpath {escape(tpath_version())}</div></header>
<main>
<div class="cards">{''.join(cards)}</div>
<section class="panel"><div class="toolbar">
<input id="q" type="search" placeholder="Filter by part, source, reason or warning" aria-label="filter">
<select id="status" aria-label="status"><option value="all">all parts</option><option value="ok">ok</option>
<option value="failed">failed</option><option value="unreadable">unreadable</option>
<option value="warnings">with warnings</option><option value="over">scallop above h</option></select>
<span class="count" id="count">{len(rows)} parts</span></div>
<table id="parts"><thead>{head}</thead><tbody>
{chr(10).join(body)}
</tbody></table>
<div class="totals">{''.join(lines) or '<span class="muted">no benchmark times stored</span>'}</div>
</section>
<p class="small muted">Cut length: cutting moves only. Est. time: the kinematic feed model of the machine each part was
planned for. Saves: machining time the region path saves against that iso-planar benchmark (negative: it takes
longer). Scallop: the largest interior scallop of the ball sweep; h is the planned scallop height (tool.scallop_mm).
Click a column head to sort.</p>
</main>
<footer>tpath QA report &middot; static files, no network needed</footer>"""
    return _doc("tpath QA report", page, script=CATALOGUE_JS)


# ---------------------------------------------------------------- part page

_PICTURE_TEXT = {
    "hillshade": "The Z-map, shaded from the upper left and tinted by height.",
    "inclination": "Angle between the surface normal and +Z; the regions group pixels of similar inclination.",
    "regions": "Each region is machined at its own B angle along the CC curves drawn over it.",
    "scallop": "Scallop left by sweeping the ball along the path; red marks pixels above the planned height h.",
    "axes": "Rotary axes along each path against machining time (kinematic feed model); the panels share the time axis.",
    "bars": "Length and machining time of the region path and the iso-planar benchmarks (paper Fig. 27).",
}


def _figure(name: str, src: str, alt: str) -> str:
    return (f'<figure><img src="{_href(src)}" alt="{escape(alt)}" loading="lazy">'
            f"<figcaption>{escape(_PICTURE_TEXT.get(name, ''))}</figcaption></figure>")


def _kv(items: list[tuple[str, Any]]) -> str:
    return '<dl class="kv">' + "".join(f"<dt>{escape(k)}</dt><dd>{escape(str(v))}</dd>" for k, v in items
                                       if v not in (None, "")) + "</dl>"


def part_page(r, *, row: dict[str, Any], pictures: dict[str, str], paths: list[dict[str, Any]], config,
              plotly_rel: str, index_rel: str, has_view: bool) -> str:
    """One part's page: key figures, warnings, pictures, 3D view, path and region tables,
    provenance. ``r`` is the :class:`~tpath.result.PartResult` read back from its file."""
    prov = dict(r.provenance)
    h = row["h_mm"]
    status = row["status"]
    m = r.metrics
    cards = [_card("status", f'<span class="badge {escape(status)}">{escape(status)}</span>')]
    if r.ok:
        cards += [
            _card("regions", str(row["n_regions"])),
            _card("curves / points", f'{int(m.get("n_curves", 0))} <small>/ {int(m.get("n_points", 0)):,}</small>'),
            _card("cut length", _f(row["path_length_mm"], 0, "mm")),
            _card("est. time", _time(row["est_time_s"])),
        ]
        for b, g in row["saving"].items():
            cards.append(_card(f"saves vs {_SHORT.get(b, b)}", _pct(g),
                               "ok" if math.isfinite(g) and g >= 0 else "bad"))
        sc = row["max_scallop_mm"]
        over = math.isfinite(sc) and math.isfinite(h) and sc > h
        cards.append(_card("max scallop", f'{_f(sc, 3)} <small>mm, h = {h:g}</small>', "bad" if over else "ok"))
        gg = row["max_gouge_mm"]
        cards.append(_card("max gouge", f'{_f(gg, 4)} <small>mm</small>',
                           "bad" if math.isfinite(gg) and math.isfinite(h) and gg > h else ""))
    cards.append(_card("warnings", str(len(row["warnings"])), "warn" if row["warnings"] else ""))
    alerts = ""
    if row["error"]:
        alerts += f'<div class="alert bad"><b>Planning failed.</b> {escape(row["error"])}</div>'
    if row["warnings"]:
        alerts += ('<div class="alert warn"><b>Warnings</b><ul class="warnlist">'
                   + "".join(f"<li>{escape(w)}</li>" for w in row["warnings"]) + "</ul></div>")
    figs = [_figure(k, pictures[k], k) for k in ("hillshade", "inclination", "regions", "scallop") if k in pictures]
    wide = [_figure(k, pictures[k], k) for k in ("axes", "bars") if k in pictures]
    sections = []
    if figs:
        sections.append(f'<section class="panel"><h2>Images</h2><div class="body grid2">{"".join(figs)}</div></section>')
    if wide:
        sections.append('<section class="panel"><h2>Paths compared</h2><div class="body">'
                        + '<div style="display:grid;gap:16px">' + "".join(wide) + "</div>"
                        + _paths_table(paths, row, h) + "</div></section>")
    if has_view:
        sections.append(f"""<section class="panel"><h2>3D view of the tool path</h2><div class="body">
<p class="small muted">CC curves of the region path over the Z-map (every point up to {6000:,}, then evenly
subsampled); drag to rotate, scroll to zoom. The view loads the report's plotly bundle from the report folder.</p>
<p><button class="btn" id="open3d">Open the 3D view</button>
<span id="colour3d" style="display:none">colour by <button class="btn on" data-colour="region">region</button>
<button class="btn" data-colour="b">B angle</button></span></p>
<div id="view3d" data-plotly="{_href(plotly_rel)}" data-view="view3d.js"></div></div></section>""")
    if len(r.regions):
        sections.append('<section class="panel"><h2>Regions</h2><div class="body">' + _regions_table(r.regions)
                        + "</div></section>")
    sections.append('<section class="panel"><h2>Provenance</h2><div class="body">' + _provenance(r, prov, config)
                    + "</div></section>")
    body = f"""<header class="top"><div class="sub"><a href="{_href(index_rel)}">&larr; catalogue</a></div>
<h1>{escape(row["part_id"])}</h1><div class="sub">source <code>{escape(row["source_path"] or "-")}</code></div></header>
<main>
<div class="cards">{''.join(cards)}</div>
{alerts}
{chr(10).join(sections)}
</main>
<footer>tpath QA report &middot; part file {escape(row["file"])}</footer>"""
    return _doc(f"{row['part_id']} - tpath QA report", body, script=PART_JS if has_view else "")


def _paths_table(paths: list[dict[str, Any]], row: dict[str, Any], h: float) -> str:
    if not paths:
        return ""
    region_t = row["est_time_s"]
    out = ['<table style="margin-top:14px"><thead><tr><th>path</th><th class="n">cut, mm</th><th class="n">link, mm</th>'
           '<th class="n">rapid, mm</th><th class="n">est. time</th><th class="n">region path saves</th>'
           '<th class="n">B travel, deg</th><th class="n">C travel, deg</th><th class="n">max scallop, mm</th>'
           '<th class="n">max gouge, mm</th></tr></thead><tbody>']
    for p in paths:
        mm = p["metrics"]
        t = mm.get("est_time_s", math.nan)
        gain = "" if p["name"] == "region" else _pct(1 - region_t / t if t and math.isfinite(t) and t > 0 else math.nan)
        out.append(
            f'<tr><td>{escape(PATH_LABELS.get(p["name"], p["name"]))}</td><td class="n">{_f(mm.get("path_length_mm"))}</td>'
            f'<td class="n">{_f(mm.get("link_length_mm"))}</td><td class="n">{_f(mm.get("rapid_length_mm"))}</td>'
            f'<td class="n">{_time(t)}</td><td class="n">{gain}</td><td class="n">{_f(mm.get("b_travel_deg"))}</td>'
            f'<td class="n">{_f(mm.get("c_travel_deg"))}</td><td class="n">{_vs_h(mm.get("max_scallop_mm", math.nan), h)}</td>'
            f'<td class="n">{_vs_h(mm.get("max_gouge_mm", math.nan), h, 4)}</td></tr>')
    out.append("</tbody></table>")
    return "".join(out)


def _regions_table(reg: np.ndarray) -> str:
    out = ['<table><thead><tr><th class="n">region</th><th class="n">group</th><th class="n">B, deg</th>'
           '<th class="n">inclination, deg</th><th class="n">area, mm²</th><th class="n">step, mm</th>'
           '<th class="n">curves</th></tr></thead><tbody>']
    for x in reg[:200]:
        out.append(
            f'<tr><td class="n">{int(x["region_id"])}</td><td class="n">{int(x["group_id"])}</td>'
            f'<td class="n">{np.degrees(x["beta_rad"]):.2f}</td>'
            f'<td class="n">{np.degrees(x["theta_min_rad"]):.1f} &ndash; {np.degrees(x["theta_max_rad"]):.1f}</td>'
            f'<td class="n">{_f(x["area_mm2"])}</td><td class="n">{_f(x["step_mm"], 3)}</td>'
            f'<td class="n">{int(x["n_curves"])}</td></tr>')
    out.append("</tbody></table>")
    if len(reg) > 200:
        out.append(f'<p class="muted small">{len(reg) - 200} more regions not listed</p>')
    return "".join(out)


def _provenance(r, prov: dict[str, Any], config) -> str:
    mesh = dict(r.mesh_info)
    left = _kv([
        ("source", prov.get("source_path")),
        ("source SHA-256", prov.get("source_sha256")),
        ("source bytes", prov.get("source_bytes")),
        ("sidecar SHA-256", prov.get("sidecar_sha256")),
        ("config SHA-256", prov.get("config_sha256")),
        ("tpath", prov.get("tpath_version")),
        ("Taichi", prov.get("taichi_version")),
        ("numpy", prov.get("numpy_version")),
        ("Python", prov.get("python_version")),
        ("arch", prov.get("arch")),
        ("host", prov.get("host")),
        ("command", prov.get("command")),
        ("started (UTC)", prov.get("started_utc")),
        ("finished (UTC)", prov.get("finished_utc")),
        ("planning, s", _f(prov.get("elapsed_s"), 2) if prov.get("elapsed_s") not in (None, "") else ""),
        ("mesh", f'{mesh.get("n_faces")} faces, {mesh.get("n_vertices")} vertices' if mesh.get("n_faces") not in (None, "") else ""),
    ])
    extra = ""
    stages = prov.get("stage_seconds_json")
    if stages:
        try:
            st = json.loads(stages)
            extra += ("<details><summary>stage times</summary>"
                      + _kv([(k, f"{float(v):.3f} s") for k, v in st.items()]) + "</details>")
        except (ValueError, TypeError):
            pass
    if config is not None:
        extra += ("<details><summary>config (as planned)</summary><pre>"
                  + escape(json.dumps(config.to_dict(), indent=2)) + "</pre></details>")
    elif prov.get("config_json"):
        extra += f"<details><summary>config (as stored)</summary><pre>{escape(str(prov['config_json']))}</pre></details>"
    return left + extra

"""The static HTML QA report of a ``tpath run`` output folder (``tpath report OUT``).

:func:`write_report` writes a catalogue page (``index.html``: every part with its status,
reason, regions, cut length, time, savings against the benchmarks, scallop and gouge
against h, warnings; sortable and filterable) and one page per part (hillshade,
inclination, regions with their CC curves, scallop map, B and C against machining time,
length and time bars, provenance, an interactive 3D view). Pictures are drawn with
matplotlib's Agg backend (:mod:`.figures`), the 3D view with plotly's bundle written once
into the report folder (:mod:`.view3d`), the pages in :mod:`.html`; :mod:`.build` ties
them together and keeps unchanged parts as drawn. The pages open from ``file://`` and
refer to no network address.

Distinct from :mod:`tpath.report`, the text summaries of ``tpath inspect``.
"""

from .build import RENDER_VERSION, ReportSummary, part_files, render_part, saving, write_report

__all__ = ["RENDER_VERSION", "ReportSummary", "part_files", "render_part", "saving", "write_report"]

"""The Markdown report of ``slam-xcheck compare --report DIR``: `document` writes
``report.md`` from `compare.pipeline.DatasetComparison`s, `figures` draws its PNGs."""

from .document import write_report as write_report

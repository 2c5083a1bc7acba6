"""Batch jobs: stimulus sets and augmentation data, rendered locally or on Ray.

A job (:class:`JobSpec`, from options or a ``JOB.toml``: :func:`load_job`) expands into
items, inputs x expressions x intensities x variants (:func:`expand_items`); :func:`run_job`
renders them on an engine (:mod:`elasticgl.jobs.engines`) and writes each output, its warp
field on request, and a row of ``OUTDIR/manifest.csv`` (:mod:`elasticgl.jobs.manifest`).
"""

from __future__ import annotations

from elasticgl.jobs.run import JobSummary, run_job
from elasticgl.jobs.spec import Item, JobSpec, Jitter, expand_items, load_job

__all__ = ["Item", "Jitter", "JobSpec", "JobSummary", "expand_items", "load_job", "run_job"]

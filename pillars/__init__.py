"""The `pillars` command and what only it uses: the roof of the house.

Floors, bottom up: `common/` (the foundation every process imports), `services/<name>/` (one package per
process, importing only `common/`), and this package, which may import both:
* `pillars.cli`: the command line;
* `pillars.system`: the process table, launcher, router, health checks, compose files, runs, recording;
* `pillars.tools`: tools on a live bus or a recording (topic tools, replay);
* `pillars.study`: experiments, their metrics, report and figures, and the benchmarks.
"""

"""The studies: one module per study, its figures beside it, one CLI
subcommand each (`ti_tendon.cli` parses; a study never imports the CLI).

* `sensitivity` — ``ti-tendon study sensitivity`` (paper §II-C, Figs. 6, 7):
  compute here, `sensitivity_statistics`, `sensitivity_figures`,
  `sensitivity_output` (CSV, model files, Rerun);
* `robustness` — ``ti-tendon study robustness``; `robustness_figures`;
* `planar_ga` — ``ti-tendon infer`` (paper §II-B, Figs. 8, 9);
* `eea` — ``ti-tendon explore`` (paper §II-E, Fig. 11);
* `canonical` — ``ti-tendon canonical`` (paper §IV, Fig. 10);
  `canonical_figures`;
* `bench` — ``ti-tendon bench``.
"""

# @package hydra.help
# clo --help: every group and option, each with its file's first comment line (read from conf/)
app_name: clo
header: |-
  clo: coding agents write robot policies as code; clo generates, evaluates and improves them
  in simulated kitchens (the paper's method, its baselines, tables and figures).
footer: |-
  The whole composed config: clo --cfg job   (one part of it: clo --cfg job --package split)
  Hydra's own flags and groups (launchers, sweepers, logging): clo --hydra-help
  More in README.md: running experiments, the config groups, where outputs land.
template: |-
  ${hydra.help.header}

  Usage:
    clo [GROUP=OPTION ...] [KEY=VALUE ...]    one run
    clo -m GROUP=A,B [KEY=1,2 ...]            a sweep: one job per combination

  Config groups (GROUP=OPTION; * marks this command line's choice):
  ${clo_options:${hydra.runtime.choices}}

  ${hydra.help.footer}

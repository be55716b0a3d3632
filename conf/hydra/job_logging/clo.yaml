# @package hydra.job_logging
# clo's job log: the console through rich's handler (on rich's global Console, the one the progress
# bars draw on, so log lines and live bars do not tear each other) and the job log file
# ${hydra.job.name}.log (clo.log) in the run directory.
version: 1
formatters:
  simple:
    format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
  rich:
    format: '%(message)s'
    datefmt: '[%X]'
filters:
  shown_elsewhere:
    (): clo.cli.ShownElsewhere
handlers:
  console:
    class: rich.logging.RichHandler
    formatter: rich
    filters: [shown_elsewhere]
    show_path: false
  file:
    class: logging.FileHandler
    formatter: simple
    filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
root:
  level: INFO
  handlers: [console, file]
disable_existing_loggers: false

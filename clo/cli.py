"""The `clo` entry point: one Hydra app for every method, task and condition (the only place
that needs a running Hydra app; the job itself runs in :func:`clo.job.runner.run_job`).

Besides the job, it owns what a person sees of it: ``clo --help`` (the groups and options read
from ``conf/``), a user error as its message alone with exit status 2, and a run's last words.
"""
from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

from clo.errors import USER_ERROR_STATUS, is_user_error

log = logging.getLogger("clo")
#: a log record with this attribute set was shown on the console already (the console handler's
#: :class:`ShownElsewhere` filter drops it; the job log keeps it)
SHOWN = "shown_on_console"
#: conf/ folders that are no user's choice: experiment=smoke's own jobs, clo's help and log settings
UNLISTED_GROUPS = ("smoke_job", "hydra/help", "hydra/job_logging")


def run(cfg) -> dict:
    """The Hydra task function (one call per job): missing archives are built before set-up. A
    single run stops on a user error with its message alone; a sweep's job fails with it (its job
    log says why) and Hydra ends the sweep with it."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from clo.archive.build import ensure_archive, reads_archive
    from clo.job.last_words import last_words
    from clo.job.runner import run_job

    hc = HydraConfig.get()
    cap_workers(cfg, int(hc.launcher.get("n_jobs", 1) or 1))
    cwd, run_dir = Path(hc.runtime.cwd), Path(hc.runtime.output_dir)

    def build_missing_archives(job) -> None:
        if reads_archive(job):
            ensure_archive(cfg, cwd)

    try:
        summary = run_job(cfg, run_dir, cwd, prepare=build_missing_archives)
    except Exception as exc:
        if not is_user_error(exc) or full_error():
            raise
        if hc.mode == RunMode.RUN:
            show(user_error_text(exc), logging.ERROR, stderr=True)
            raise SystemExit(USER_ERROR_STATUS) from None
        log.error("%s", exc)
        raise
    show(last_words(run_dir))
    return summary


def cap_workers(cfg, parallel_jobs: int) -> None:
    """Evaluation workers x jobs running side by side on this machine never exceed its cores."""
    from omegaconf import open_dict

    cores = os.cpu_count() or 1
    allowed = max(1, cores // max(1, parallel_jobs))
    if cfg.runtime.workers > allowed:
        log.info("runtime.workers=%d with %d parallel job(s) on %d cores: using %d", cfg.runtime.workers,
                 parallel_jobs, cores, allowed)
        with open_dict(cfg):
            cfg.runtime.workers = allowed


def full_error() -> bool:
    """``HYDRA_FULL_ERROR=1``: every error keeps its whole traceback, a user's too."""
    return os.environ.get("HYDRA_FULL_ERROR") == "1"


class ShownElsewhere(logging.Filter):
    """The console handler's filter (conf/hydra/job_logging/clo.yaml): drops the records marked
    :data:`SHOWN`, which :func:`show` printed as a block of their own."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not getattr(record, SHOWN, False)


def show(text: str, level: int = logging.INFO, stderr: bool = False) -> None:
    """Print ``text`` as a block of its own (on the console the progress bars use, or on stderr)
    and write it to the job log (clo.log)."""
    if stderr:
        sys.stderr.write(text + "\n")
    else:
        from rich import get_console

        get_console().print(text, markup=False, highlight=False, soft_wrap=True)
    log.log(level, "%s", text, extra={SHOWN: True})


def user_error_text(exc: BaseException) -> str:
    return f"clo: error: {exc}"


def exit_on_user_error(func):
    """``func()``; a user error (not under ``HYDRA_FULL_ERROR=1``) is printed alone and exits with
    :data:`USER_ERROR_STATUS`, anything else goes on to Hydra's report (its traceback)."""
    try:
        return func()
    except Exception as exc:
        if not is_user_error(exc) or full_error():
            raise
        sys.stderr.write(user_error_text(exc) + "\n")  # no job log here: Hydra's own logging is set up
        raise SystemExit(USER_ERROR_STATUS) from None


def report_user_errors() -> None:
    """Hydra reports whatever its app raises outside a single run's job (a sweep's failed job at
    the end of the sweep, a callback's error) with a traceback and exit status 1, in
    ``hydra._internal.utils.run_and_report``; a user error goes through :func:`exit_on_user_error`
    first."""
    from hydra._internal import utils

    if not getattr(utils.run_and_report, "clo_reports_user_errors", False):
        hydra_report = utils.run_and_report

        def run_and_report(func):
            return hydra_report(lambda: exit_on_user_error(func))

        run_and_report.clo_reports_user_errors = True
        utils.run_and_report = run_and_report


def first_comment(path: Path) -> str:
    """An option file's first comment line (a ``# @package`` directive aside): its line in --help."""
    for line in path.read_text().splitlines():
        text = line.lstrip("#").strip()
        if line.startswith("#") and text and not text.startswith("@package"):
            return text
    return ""


def config_groups(conf_dir: Path) -> dict[str, dict[str, str]]:
    """Each user-facing group in ``conf_dir`` (folders, schema nodes never) -> option -> its line."""
    groups: dict[str, dict[str, str]] = {}
    for path in sorted(conf_dir.rglob("*.yaml")):
        group = path.parent.relative_to(conf_dir).as_posix()
        if group != "." and group not in UNLISTED_GROUPS:
            groups.setdefault(group, {})[path.stem] = first_comment(path)
    return groups


def options_help(choices) -> str:
    """The ``${clo_options:...}`` resolver of conf/hydra/help/clo.yaml: every group (in the
    defaults list's order) and its options, one line each; ``*`` marks this command line's choice."""
    from omegaconf import OmegaConf

    from clo.config import CONF_DIR

    order = [next(iter(d)) for d in OmegaConf.load(CONF_DIR / "config.yaml").defaults if not isinstance(d, str)]
    groups = config_groups(CONF_DIR)
    lines = []
    for group in sorted(groups, key=lambda g: order.index(g) if g in order else len(order)):
        options = groups[group]
        width = max(map(len, options))
        lines.append(f"{group}:")
        lines += [f"  {'*' if choices.get(group) == name else ' '} {name:<{width}}  {text}"
                  for name, text in options.items()]
    return "\n".join(lines).replace("$", "$$")  # Hydra fills the template with string.Template


def main() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import hydra
    from omegaconf import OmegaConf

    from clo.config import CONF_DIR, register_configs

    register_configs()
    if not OmegaConf.has_resolver("clo_options"):
        OmegaConf.register_new_resolver("clo_options", options_help, use_cache=False)
    report_user_errors()
    app = hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")(run)
    app()


if __name__ == "__main__":
    sys.exit(main())

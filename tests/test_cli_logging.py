"""The job log: clo.log in the run directory, and the console through rich's handler on the console
the progress bars draw on, which leaves out what the CLI showed as a block of its own."""
from __future__ import annotations

import logging
import logging.config

from omegaconf import OmegaConf
from rich import get_console
from rich.logging import RichHandler

from clo.cli import SHOWN


def test_job_logging_is_clo_log_and_the_progress_bars_console(conf_dir, tmp_path):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from clo.config import register_configs

    register_configs()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(conf_dir), version_base="1.3"):
        cfg = compose(config_name="config", return_hydra_config=True)
    cfg.hydra.runtime.output_dir = str(tmp_path)
    settings = OmegaConf.to_container(cfg.hydra.job_logging, resolve=True)
    root = logging.getLogger()
    before = root.handlers[:], root.level
    try:
        logging.config.dictConfig(settings)
        console = next(h for h in root.handlers if isinstance(h, RichHandler))
        assert console.console is get_console()  # rich.progress.Progress draws on it by default
        logging.getLogger("clo").info("a line")
        logging.getLogger("clo").info("a block", extra={SHOWN: True})
        assert not console.filter(logging.makeLogRecord({"msg": "a block", SHOWN: True}))
        for h in root.handlers:
            h.flush()
        text = (tmp_path / "clo.log").read_text()
        assert "a line" in text and "a block" in text
    finally:
        for h in root.handlers:
            h.close()
        root.handlers[:], root.level = before

"""The command line's logging: library loggers reach stderr, debug only with --debug."""

from __future__ import annotations

import logging

from qftsynth.cli.main import configure_logging


def test_configure_logging_levels_and_one_handler(capsys):
    logger = logging.getLogger("qftsynth")
    before = list(logger.handlers)
    try:
        configure_logging(debug=False)
        configure_logging(debug=True)
        ours = [h for h in logger.handlers if getattr(h, "_qftsynth_cli", False)]
        assert len(ours) == 1 and logger.level == logging.DEBUG
        logging.getLogger("qftsynth.synth.driver").debug("stage done")
        configure_logging(debug=False)
        logging.getLogger("qftsynth.synth.driver").debug("hidden")
        logging.getLogger("qftsynth.check").warning("shown")
        err = capsys.readouterr().err
        assert "stage done" in err and "hidden" not in err and "shown" in err
    finally:
        for h in list(logger.handlers):
            if h not in before:
                logger.removeHandler(h)
        logger.setLevel(logging.NOTSET)

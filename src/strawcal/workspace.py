"""A campaign as the commands see it: its folder, its lock and its evaluator.

``Campaign.open`` resolves the folder (``runs/<name>`` by default), takes the campaign's
lock while it simulates, and builds the ``Evaluator`` every simulating stage shares; a
replay (a responses file) needs neither. The CLI only parses options into this.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .campaign import CampaignLock, Evaluator
from .config import Config
from .errors import ConfigError
from .store import missing_dirs, remove_empty

RUNS_ROOT = Path("runs")


@dataclass(frozen=True)
class SimulationOptions:
    """How a campaign's simulations run (the CLI's simulation options)."""

    fidelity: str = "quick"
    jobs: int | None = None
    executor: str = "local"
    scheduler: str | None = None
    backend: str = "liggghts"
    retry_failed: bool = False


def campaign_dir(config: Config, name: str | None = None, folder: str | Path | None = None) -> Path:
    """``folder`` if given, else ``runs/<name or the config's campaign name>``; both given is an
    error (one would be ignored)."""
    if name and folder:
        raise ConfigError(f"--name {name} and --out {folder} both name the campaign folder; give one "
                          "of them")
    return Path(folder) if folder else RUNS_ROOT / (name or config.campaign.name)


@dataclass
class Campaign:
    config: Config
    folder: Path
    evaluator: Evaluator | None

    def stage_dir(self, stage: str, out: str | Path | None = None) -> Path:
        return Path(out) if out else self.folder / stage

    @classmethod
    @contextlib.contextmanager
    def open(cls, config: Config, folder: Path, options: SimulationOptions | None, *,
             progress: Callable[[Any, Any], None] | None = None,
             log: Callable[[str], None] | None = None) -> Iterator[Campaign]:
        """The campaign in ``folder``; with ``options`` (it simulates) under its lock and with an
        evaluator, without them (a replay) neither."""
        if options is None:
            yield cls(config, Path(folder), None)
            return
        folder = Path(folder)
        if options.executor == "dask" and options.scheduler:
            from .executors import connect_scheduler
            connect_scheduler(options.scheduler).close()
        made = missing_dirs(folder)
        ev = Evaluator(config, folder, fidelity=options.fidelity, jobs=options.jobs,
                       executor=options.executor, scheduler=options.scheduler,
                       backend=options.backend, retry_failed=options.retry_failed,
                       progress=progress, log=log)
        try:
            with CampaignLock(folder):
                yield cls(config, folder, ev)
        except BaseException:
            if made and [p.name for p in folder.iterdir()] == [".lock"]:
                (folder / ".lock").unlink()  # it failed before its first run: no campaign is left
                remove_empty(made)
            raise

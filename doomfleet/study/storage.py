"""Where a study's workers meet: Optuna's journal file in the study's folder (nothing to start;
it survives a kill) or a database (`--storage postgresql://USER@HOST/DB`) for workers on many
machines. The study file's text is kept in the storage, so a worker that joins needs only the
study's name and the storage."""
from __future__ import annotations

import logging
import os

from common.config import ConfigError

JOURNAL = "journal.log"


def quiet() -> None:
    """Optuna's own lines (a trial finished, a trial pruned) say less than ours: warnings only."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    logging.getLogger("alembic").setLevel(logging.WARNING)


def open_storage(url: str, folder: str):
    """The Optuna storage: `url` (a database, e.g. postgresql://...; sqlite:///FILE also works),
    or the journal file in `folder`."""
    import optuna
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    quiet()
    if url:
        if "://" not in url:
            raise ConfigError(f"--storage {url!r}: a database URL such as postgresql://USER:PASSWORD@HOST/DB")
        try:
            return optuna.storages.RDBStorage(url)
        except ImportError as e:
            raise ConfigError(f"--storage {url.split('://')[0]}://...: its database driver is not installed ({e}); "
                              "PostgreSQL's comes with doomfleet (psycopg): postgresql://USER:PASSWORD@HOST/DB") from None
        except Exception as e:  # a database that is away or refuses us: say which, and what to check
            raise ConfigError(f"cannot open the study storage {url.split('@')[-1]}: {e.__class__.__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else ''} (is the database up, and the URL's "
                              f"user, password and database right?)") from None
    os.makedirs(folder, exist_ok=True)
    return JournalStorage(JournalFileBackend(os.path.join(folder, JOURNAL)))


def kept_path(folder: str, path: str) -> str:
    """A path as the storage keeps it: from the study's folder where it lies inside the folder's
    parent (a study's trials, its preset beside it), so that a journal committed with the study
    names no machine's paths; otherwise as it is."""
    if not path:
        return ""
    rel = os.path.relpath(os.path.abspath(path), os.path.abspath(folder))
    return path if rel.startswith(os.pardir + os.sep + os.pardir + os.sep + os.pardir) else rel


def stored_path(folder: str, kept: str | None) -> str:
    """kept_path's inverse (an absolute path, as older journals kept them, stays as it is)."""
    return os.path.normpath(os.path.join(folder, kept)) if kept else ""

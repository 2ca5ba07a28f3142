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

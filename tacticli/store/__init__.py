"""The MCAP trial store: one file per session, a dataset is a file or a folder of files."""

from tacticli.store.reader import (
    ReadReport,
    dataset_files,
    iter_file,
    iter_trials,
    read_trials,
    recover,
    validate,
)
from tacticli.store.writer import SessionWriter, topic_for, write_session

__all__ = [
    "ReadReport",
    "SessionWriter",
    "dataset_files",
    "iter_file",
    "iter_trials",
    "read_trials",
    "recover",
    "topic_for",
    "validate",
    "write_session",
]

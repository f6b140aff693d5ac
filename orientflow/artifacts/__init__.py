"""Run artifacts: the ``result.h5`` of one run, written atomically, and read back cheaply.

The schema is documented in ``docs/artifacts.md``.  Everything a table needs (status, error,
config, versions, provenance, scores, timings, diagnostics, fitted parameters) is stored as
HDF5 attributes, so :func:`read_summary` never loads a dataset.  Fields and maps are datasets
written only at the output level asked for (``scalars`` < ``maps`` < ``fields``).

By job:

* :mod:`~orientflow.artifacts.record`: :class:`RunRecord` (what a run writes), the file
  name and statuses, the writing process's provenance;
* :mod:`~orientflow.artifacts.hdf5`: values as HDF5 attributes and datasets, and back;
* :mod:`~orientflow.artifacts.files`: atomic writes, stale partial files, failure records;
* :mod:`~orientflow.artifacts.write`: building and writing ``result.h5``;
* :mod:`~orientflow.artifacts.read`: reading it back.

This package re-exports the public names; modules of orientflow import the submodules.
"""

from orientflow.artifacts import files
from orientflow.artifacts.files import (
    CLAIM_NAME,
    FAILURE_LINE,
    FAILURE_NAME,
    ResultWriteError,
    read_failure_record,
    remove_partial_files,
    write_bytes_atomically,
    write_error,
    write_failure_record,
)
from orientflow.artifacts.hdf5 import (
    MAX_ARRAY_ATTRIBUTE,
    MAX_JSON_DEPTH,
    attr_value,
    hdf5_text,
    read_attrs,
    set_attrs,
    to_json,
)
from orientflow.artifacts.read import (
    SUMMARY_TIMEOUT_S,
    read_arrays,
    read_fit_history,
    read_summary,
    read_summary_isolated,
)
from orientflow.artifacts.record import (
    MAX_STEM,
    RESULT_NAME,
    SCHEMA,
    SCHEMA_VERSION,
    STATUS_CHECKPOINT,
    STATUS_COMPLETED,
    STATUS_FAILED,
    STATUS_INTERRUPTED,
    STATUSES,
    RunRecord,
    environment,
    git_commit,
    safe_stem,
)
from orientflow.artifacts.write import result_image, write_result
from orientflow.errors import ArtifactError

__all__ = ["CLAIM_NAME", "FAILURE_LINE", "FAILURE_NAME", "MAX_ARRAY_ATTRIBUTE",
           "MAX_JSON_DEPTH", "MAX_STEM", "RESULT_NAME", "SCHEMA", "SCHEMA_VERSION",
           "STATUSES", "STATUS_CHECKPOINT", "STATUS_COMPLETED", "STATUS_FAILED",
           "STATUS_INTERRUPTED", "SUMMARY_TIMEOUT_S", "ArtifactError", "ResultWriteError",
           "RunRecord", "attr_value", "environment", "files", "git_commit", "hdf5_text",
           "read_arrays", "read_attrs", "read_fit_history", "read_failure_record",
           "read_summary", "read_summary_isolated", "remove_partial_files", "result_image",
           "safe_stem", "set_attrs", "to_json", "write_bytes_atomically", "write_error",
           "write_failure_record", "write_result"]

"""Results database (SQLite): runs, generations, individuals, lineage, learning curves, trajectories.

See docs/results_schema.md for the schema."""

from mjxevo.store.db import (
    BRAIN_SIZE,
    DESCRIPTOR_KEYS,
    SCHEMA_VERSION,
    GenerationRecord,
    IndividualRecord,
    ResultsDB,
    ResultsDBError,
    canonical_json,
    decode_array,
    encode_array,
    results_path,
)

__all__ = [
    "BRAIN_SIZE",
    "DESCRIPTOR_KEYS",
    "SCHEMA_VERSION",
    "GenerationRecord",
    "IndividualRecord",
    "ResultsDB",
    "ResultsDBError",
    "canonical_json",
    "decode_array",
    "encode_array",
    "results_path",
]

"""The study's derived tables, kept importable from here for the sweep's modules: they are analysis
of results and live in fluidsweep/analysis/derived.py."""

from fluidsweep.analysis.derived import (
    DRY_THRESHOLD,
    GAMMA_KEY,
    MEASURED,
    STUDY_VOIDAGE,
    VELOCITY_KEY,
    bed_keys,
    dry_bed,
    dry_reference,
    first_cohesive_bracket,
    groups,
    line_keys,
    measured_transition,
    mixing_relative_to_dry,
    mixing_table,
    no_umf,
    umf_by_surface_tension,
    umf_lines,
    umf_numbers,
)

__all__ = [
    "DRY_THRESHOLD",
    "GAMMA_KEY",
    "MEASURED",
    "STUDY_VOIDAGE",
    "VELOCITY_KEY",
    "bed_keys",
    "dry_bed",
    "dry_reference",
    "first_cohesive_bracket",
    "groups",
    "line_keys",
    "measured_transition",
    "mixing_relative_to_dry",
    "mixing_table",
    "no_umf",
    "umf_by_surface_tension",
    "umf_lines",
    "umf_numbers",
]

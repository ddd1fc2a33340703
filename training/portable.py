"""Training logs and model metadata without machine paths.

A recipe records its arguments (data folders, output files) in its log and in the model's
`tosc.training` metadata; an absolute path there means nothing on another machine. Every
absolute path is kept as its last two parts (`/tmp/dae-data/train` -> `dae-data/train`):
the folder the recipe made and the file in it, as run.sh names them.
"""

import os


def portable(value):
    """`value` (nested dicts, lists, strings) with every absolute path shortened."""
    if isinstance(value, dict):
        return {k: portable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [portable(v) for v in value]
    if isinstance(value, str) and os.path.isabs(value):
        parts = [p for p in value.split(os.sep) if p]
        return "/".join(parts[-2:])
    return value

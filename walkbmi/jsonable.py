"""Convert numpy values inside nested containers to plain JSON types."""
from __future__ import annotations

import numpy as np


def jsonable(obj):
    """dicts, lists, tuples, numpy scalars and arrays -> JSON-serializable Python objects."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj

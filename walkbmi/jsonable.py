"""Convert numpy values inside nested containers to plain JSON types."""
from __future__ import annotations

import numpy as np


def jsonable(obj):
    """Turn numpy values inside nested containers into JSON-serializable Python objects.

    Parameters
    ----------
    obj : object
        A dict, list, tuple, numpy scalar or array, nested in any way; other values pass
        through unchanged.

    Returns
    -------
    object
        The same structure with dict keys as str, tuples as lists, numpy scalars as Python
        numbers and arrays as nested lists.

    Examples
    --------
    >>> import json
    >>> import numpy as np
    >>> from walkbmi.jsonable import jsonable
    >>> json.dumps(jsonable({1: (np.float64(0.5), np.arange(3)), "ok": np.bool_(True)}))
    '{"1": [0.5, [0, 1, 2]], "ok": true}'
    """
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj

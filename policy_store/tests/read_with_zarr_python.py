"""Reads a capfarm policy store with zarr-python (v3) and compares it with
the values the Rust test wrote as raw little-endian files.

Usage: python3 read_with_zarr_python.py MANIFEST.json
Exit 0 and a last line "zarr-python: N arrays ok" when everything matches.
"""

import json
import sys
import warnings

# A saver killed part-way leaves a directory under .staging/, which
# zarr-python lists and warns about ("not recognized as a component of a
# Zarr hierarchy"); the test leaves one on purpose.
warnings.filterwarnings("ignore", message="Object at .staging is not recognized")

try:
    import numpy as np
    import zarr
except ImportError as e:  # the Rust test checks this first, with the install hint
    sys.exit(f"zarr-python is not installed ({e}): pip install 'zarr>=3'")

if int(zarr.__version__.split(".")[0]) < 3:
    sys.exit(f"zarr-python {zarr.__version__} reads Zarr v2 only: pip install 'zarr>=3'")

manifest = json.load(open(sys.argv[1]))
root = zarr.open_group(manifest["store"], mode="r")
assert root.attrs["capfarm_policy_store"] == 1, dict(root.attrs)

entries = manifest["entries"]
kinds = sorted({e["kind"] for e in entries})
assert sorted(root.group_keys()) == kinds, (sorted(root.group_keys()), kinds)
for kind in kinds:
    keys = sorted(e["key"] for e in entries if e["kind"] == kind)
    assert sorted(root[kind].group_keys()) == keys, (kind, sorted(root[kind].group_keys()), keys)

n = 0
for e in entries:
    group = root[f"{e['kind']}/{e['key']}"]
    expected = dict(e["attributes"])
    expected["capfarm_arrays"] = [a["name"] for a in e["arrays"]]
    assert dict(group.attrs) == expected, (dict(group.attrs), expected)
    assert sorted(group.array_keys()) == sorted(a["name"] for a in e["arrays"])
    for a in e["arrays"]:
        arr = group[a["name"]]
        want_dtype = np.dtype(a["dtype"]).newbyteorder("<")
        assert arr.dtype == want_dtype.newbyteorder("="), (a["name"], arr.dtype, want_dtype)
        assert list(arr.shape) == a["shape"], (a["name"], arr.shape, a["shape"])
        want = np.fromfile(a["raw"], dtype=want_dtype).reshape(a["shape"])
        got = np.asarray(arr[...])
        # Bit for bit (NaN payloads and signed zeros included).
        assert got.astype(want_dtype).tobytes() == want.tobytes(), f"{e['kind']}/{e['key']}/{a['name']} differs"
        n += 1

print(f"zarr-python {zarr.__version__}, numpy {np.__version__}")
print(f"zarr-python: {n} arrays ok")

"""Every ctypes struct of quadvmc.contract has Rust's layout: size, alignment, every field's
offset and size. Against the layout generated beside the structs (RUST_LAYOUT), or, with
`--rust-layout-on-stdin`, against the one the Rust test hands over from the compiler now."""

import ctypes
import json
import sys
import unittest

from quadvmc import contract as c


def differences(rust_layout):
    """What differs between ctypes and `rust_layout` (name -> (size, align, {field: (offset, size)}))."""
    out = []
    for name, (size, align, fields) in rust_layout.items():
        t = getattr(c, name, None)
        if t is None:
            out.append(f"{name}: no ctypes struct")
            continue
        if ctypes.sizeof(t) != size or ctypes.alignment(t) != align:
            out.append(f"{name}: size/align {ctypes.sizeof(t)}/{ctypes.alignment(t)}, Rust {size}/{align}")
        names = [f for f, _ in t._fields_]
        if names != list(fields):
            out.append(f"{name}: fields {names}, Rust {list(fields)}")
        for field, (offset, fsize) in fields.items():
            d = getattr(t, field, None)
            if d is None or (d.offset, d.size) != (offset, fsize):
                got = None if d is None else (d.offset, d.size)
                out.append(f"{name}.{field}: (offset, size) {got}, Rust {(offset, fsize)}")
    return out


class Layout(unittest.TestCase):
    def test_every_struct_has_rusts_layout(self):
        self.assertEqual(differences(c.RUST_LAYOUT), [])

    def test_sample_types_carry_rusts_type_names(self):
        self.assertEqual(c.PlanSample.type_name(), "qv::PlanSample")
        self.assertFalse(hasattr(c.Header, "type_name"))


if __name__ == "__main__":
    if "--rust-layout-on-stdin" in sys.argv:
        layout = {k: (v[0], v[1], {f: tuple(x) for f, x in v[2].items()}) for k, v in json.load(sys.stdin).items()}
        diff = differences(layout)
        print("\n".join(diff) or f"{len(layout)} types: every size, alignment and offset is Rust's")
        sys.exit(1 if diff else 0)
    unittest.main()

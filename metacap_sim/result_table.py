"""The table of every result type (one chamber, network, quadrature), from its ``columns()``
(header ``name_unit``, SI): a CSV file (one ``# comment`` line, the header, the rows) or a
labelled xarray Dataset."""

import csv


def write_csv(path, comment, cols):
    """Write (header, array) columns as CSV after one ``# comment`` line, 12 digits."""
    with open(path, "w", newline="") as handle:
        handle.write(f"# {comment}\n")
        writer = csv.writer(handle)
        writer.writerow([h for h, _ in cols])
        for row in zip(*(c for _, c in cols)):
            writer.writerow([f"{v:.12g}" for v in row])


def to_xarray(cols, attrs):
    """An ``xarray.Dataset`` of the (header, array) columns along the dimension ``point``
    (the saved points; a snap's onset and landing share a time), with ``t_s`` as its time
    coordinate; each variable keeps its unit in its name, as in the CSV; ``attrs``: the
    dataset's attributes (scene, model, solver, t1)."""
    import xarray as xr

    (_, t), rest = cols[0], cols[1:]
    return xr.Dataset({head: ("point", values) for head, values in rest},
                      coords={"t_s": ("point", t)}, attrs=attrs)

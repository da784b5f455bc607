"""The CSV file of every result type (one chamber, network, quadrature): one ``# comment``
line, a header of ``name_unit`` columns (SI), then the rows."""

import csv


def write_csv(path, comment, cols):
    """Write (header, array) columns as CSV after one ``# comment`` line, 12 digits."""
    with open(path, "w", newline="") as handle:
        handle.write(f"# {comment}\n")
        writer = csv.writer(handle)
        writer.writerow([h for h, _ in cols])
        for row in zip(*(c for _, c in cols)):
            writer.writerow([f"{v:.12g}" for v in row])

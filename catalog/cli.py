"""What ``jamsweep catalog ...`` prints."""

from __future__ import annotations

from .catalog import rebuild_index
from .index import index_path
from .records import COMPLETE, CORRUPT, FAILED


def cli_rebuild(results_dir="results") -> str:
    """Rebuild the index of ``results_dir`` from its run files; return a one-paragraph summary.

    The summary gives the number of runs by status and sweep, names every corrupt file with
    its error (those need attention: rerun or delete them), and says where the index is.
    """
    cat = rebuild_index(results_dir)
    df = cat.df
    counts = df["status"].value_counts()
    status = ", ".join(f"{counts.get(s, 0)} {s}" for s in (COMPLETE, FAILED, CORRUPT))
    sweeps = df["sweep"].value_counts().sort_index()
    runs = f"{len(df)} run{'s' if len(df) != 1 else ''}"
    text = (f"Rebuilt the catalog index of {cat.results_dir.resolve()}: {runs} ({status})"
            f" in {len(sweeps)} sweep{'s' if len(sweeps) != 1 else ''}"
            + (" (" + ", ".join(f"{s}: {n}" for s, n in sweeps.items()) + ")" if len(sweeps) else "")
            + ".")
    corrupt = df[df["status"] == CORRUPT]
    if len(corrupt):
        text += " Corrupt files, to rerun or delete: " + "; ".join(
            f"{p} ({e})" for p, e in zip(corrupt["path"], corrupt["error"])) + "."
    failed = df[df["status"] == FAILED]
    if len(failed):
        text += (f" {len(failed)} failed run{'s are' if len(failed) != 1 else ' is'} listed with "
                 "its error in the catalog (status='failed').")
    return text + f" Index: {index_path(cat.results_dir).resolve()}."

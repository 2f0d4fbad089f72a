"""Writing a matplotlib figure: atomically, in the format its file name asks for."""

from __future__ import annotations

import os

from pshell.errors import InputError


def save_figure(fig, plt, path: str) -> None:
    """Write ``fig`` to ``path`` atomically in the format of its suffix."""
    from pshell.io import atomic_path

    fmt = os.path.splitext(path)[1].lstrip(".").lower() or "png"
    if fmt not in fig.canvas.get_supported_filetypes():
        plt.close(fig)
        raise InputError(f"{path}: unsupported image format {fmt!r} (allowed: "
                         f"{', '.join(sorted(fig.canvas.get_supported_filetypes()))})")
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=130, format=fmt)
    finally:
        plt.close(fig)

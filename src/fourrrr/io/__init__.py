"""Files in and out: atomic writes, safe paths."""

from fourrrr.io.files import (
    PathError,
    atomic_write_bytes,
    atomic_write_text,
    check_output,
    check_output_folder,
    read_input_bytes,
    save_figure,
)

__all__ = [
    "PathError",
    "atomic_write_bytes",
    "atomic_write_text",
    "check_output",
    "check_output_folder",
    "read_input_bytes",
    "save_figure",
]

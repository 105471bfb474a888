"""What every layer of the package leans on and nothing of it knows the
paper: folders and atomic writers (``paths``), file locks (``locks``), one-line
fault notices (``notices``), the device check (``devices``), the portable CPU
numerics (``numerics``) and huge pages for torch's allocator (``allocator``)."""

"""Whether this torch can compute on the device a command or notebook names:
checked before anything is written, with the one line that says what to do."""
from __future__ import annotations

# pip's index of CUDA builds of torch (CUDA 12.6; .../whl/cu130 holds the CUDA 13.0 builds)
CUDA_WHEEL_INDEX = "https://download.pytorch.org/whl/cu126"


def check_device(device: str) -> None:
    """Refuse a ``--device`` this torch cannot run on, in one line, before a
    command writes anything (torch itself fails at the first tensor moved
    there, deep in a run that has written files by then)."""
    import torch

    try:
        kind = torch.device(device)
    except (RuntimeError, ValueError):
        raise ValueError(f"--device {device}: not a torch device; expected cpu, cuda, cuda:1 ...") from None
    if kind.type == "cuda":
        if torch.version.cuda is None and torch.version.hip is None:
            version = torch.__version__.split("+")[0]
            raise ValueError(f"this torch is a CPU build; use --device cpu, or install a CUDA build: "
                             f"pip install torch=={version} --index-url {CUDA_WHEEL_INDEX}")
        count = torch.cuda.device_count()
        if count == 0:
            raise ValueError(f"--device {device}: this torch is a CUDA build but sees no GPU "
                             "(check nvidia-smi and CUDA_VISIBLE_DEVICES), or use --device cpu")
        if kind.index is not None and kind.index >= count:
            raise ValueError(f"--device {device}: this machine shows {count} GPU(s), cuda:0 to cuda:{count - 1}")
    elif kind.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"--device {device}: this torch or machine has no MPS (Apple GPU) support; "
                         "use --device cpu")

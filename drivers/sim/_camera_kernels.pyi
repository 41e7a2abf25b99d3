# Types of the C module drivers/sim/_camera_kernels.c (its docstring gives the shapes). Each
# buffer is a C-contiguous numpy array of the dtype its docstring names.
from numpy.typing import NDArray

def blur_at(drawn: NDArray, neighbours: NDArray, pixels: NDArray, frame: NDArray, /) -> None: ...

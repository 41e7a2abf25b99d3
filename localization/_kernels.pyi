# Types of the C module localization/_kernels.c (its docstrings give units and frames). Each
# buffer is a C-contiguous numpy array of the dtype its docstring names.
from numpy.typing import NDArray

def crossings(
    frame: NDArray,
    pixels: NDArray,
    rays: int,
    samples: int,
    white_min: int,
    white_max_spread: int,
    green_min: int,
    green_margin: int,
    max_run: NDArray,
    gap: int,
    distances: NDArray,
    cos: NDArray,
    sin: NDArray,
    out_rays: NDArray,
    out_centres: NDArray,
    out_points: NDArray,
    /,
) -> tuple[int, int, float]: ...
def weigh(
    particles: NDArray,
    weights: NDArray,
    points: NDArray,
    dx: float,
    dy: float,
    dtheta: float,
    max_range: float,
    max_points: int,
    band_edges: NDArray,
    rasters: NDArray,
    rows: int,
    cols: int,
    x0: float,
    y0: float,
    inverse: float,
    log_floor: float,
    log_step: float,
    /,
) -> tuple[int, float, float]: ...
def move(
    particles: NDArray,
    noise: NDArray,
    dx: float,
    dy: float,
    dtheta: float,
    sigma_trans: float,
    sigma_strafe: float,
    sigma_rot: float,
    /,
) -> None: ...
def cluster(
    particles: NDArray, weights: NDArray, radius: float, heading_tolerance: float, covariance: NDArray, /
) -> tuple[int, float, float, float, float]: ...
def first_bright(frame: NDArray, pixels: NDArray, rays: int, samples: int, brightness: int, out: NDArray, /) -> int: ...

# Types of the C module robot_agent/geometry/_kernels.c (its docstrings give units and frames).
# Each buffer is a C-contiguous float64 numpy array.
from numpy.typing import NDArray

def leader_motion(
    now: float,
    step: float,
    stamp: float,
    s: float,
    dt: float,
    rates: NDArray,
    out_s: NDArray,
    out_rates: NDArray,
    /,
) -> None: ...
def follower_reference(
    s_c: NDArray,
    u_c: NDArray,
    p_initial: float,
    p_ramps: NDArray,
    q_initial: float,
    q_ramps: NDArray,
    nodes: NDArray,
    spans: NDArray,
    coefficients: NDArray,
    length: float,
    closed: bool,
    start: NDArray,
    end: NDArray,
    out: NDArray,
    /,
) -> bool: ...
def path_window(
    x: float,
    y: float,
    theta: float,
    s: float,
    reach: float,
    fractions: NDArray,
    fit: NDArray,
    nodes: NDArray,
    spans: NDArray,
    coefficients: NDArray,
    length: float,
    closed: bool,
    start: NDArray,
    end: NDArray,
    out: NDArray,
    /,
) -> tuple[float, float, float, float, float, float, float]: ...

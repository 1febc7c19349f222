"""native: a handwritten numpy/scipy pipeline for 2D SLAM least squares.

Depends on numpy and scipy (and `sparseqr` for the QR solvers) only.
"""

from .dataset import Dataset as Dataset
from .dataset import DatasetError as DatasetError
from .dataset import IterationRecord as IterationRecord
from .dataset import Result as Result
from .dataset import StateLayout as StateLayout
from .dataset import from_arrays as from_arrays
from .dataset import load as load
from .dataset import save as save
from .linear_system import PriorWeight as PriorWeight
from .linear_system import assemble_whitened_system as assemble_whitened_system
from .linear_system import build_linear_system as build_linear_system
from .noise import sqrt_information as sqrt_information
from .noise import whiten as whiten
from .solvers import METHODS as METHODS
from .solvers import LinearSolution as LinearSolution
from .solvers import ProblemTooLarge as ProblemTooLarge
from .solvers import SolverName as SolverName
from .solvers import SolverUnavailable as SolverUnavailable
from .solvers import available_methods as available_methods
from .solvers import solve as solve

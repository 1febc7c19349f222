"""The checker's one problem model: typed variables and factors, and the exact whitened
linearization every check judges estimates in (`model`); the course datasets (`course`) and
the planar pose graphs (`pose_graph`) become it."""

from .course import course_problem as course_problem
from .model import Estimate as Estimate
from .model import FactorBlock as FactorBlock
from .model import FactorKind as FactorKind
from .model import Problem as Problem
from .model import VariableBlock as VariableBlock
from .model import VariableKind as VariableKind
from .pose_graph import pose_graph_problem as pose_graph_problem

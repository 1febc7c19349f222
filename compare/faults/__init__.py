"""Typical implementation faults, injected into the native side to prove the checks can fail.

`catalogue` lists every fault once (`FAULTS`, one record type `Fault`), each saying which
problems it applies to in the problem model (`compare.problem`: its pose variables and the
factor kinds it changes; `check_applies` refuses the others). The course's faults are
injected by `linearization` (native's linearization with one of them) and `injection` (the
faulty native side against GTSAM, judged: `inject` → `FaultReport`); the pose graphs' by
`pose_graph` (`faulty_side`). `separation` measures how far each fault lands from GTSAM's
estimate in the agreement rule's own units (``compare --list-faults --separation``).
"""

from .catalogue import FAULT_NAMES as FAULT_NAMES
from .catalogue import FAULTS as FAULTS
from .catalogue import Fault as Fault
from .catalogue import FaultName as FaultName
from .catalogue import UnknownFault as UnknownFault
from .catalogue import catalogue_table as catalogue_table
from .catalogue import check_applies as check_applies
from .catalogue import get_fault as get_fault
from .injection import FaultReport as FaultReport
from .injection import FaultStatus as FaultStatus
from .injection import changes_answer as changes_answer
from .injection import fault_json_dict as fault_json_dict
from .injection import inject as inject
from .injection import solve_with_fault as solve_with_fault
from .linearization import faulty_cost as faulty_cost
from .linearization import faulty_linearize as faulty_linearize
from .pose_graph import POSE_GRAPH_FAULTS as POSE_GRAPH_FAULTS
from .pose_graph import PoseGraphFault as PoseGraphFault
from .pose_graph import faulty_side as faulty_side

"""Where the student's code runs: a child process inside a bubblewrap sandbox.

`bubblewrap` builds the sandbox (namespaces, limits, scratch folders); `runner` is the parent
side (`Worker`: start the child, send it calls, read its answers); `child/` holds the only files
the sandbox binds in: the worker and the modules it loads beside itself.
"""

from .bubblewrap import SandboxError as SandboxError
from .runner import CallOutcome as CallOutcome
from .runner import Worker as Worker

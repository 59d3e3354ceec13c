"""The Python side of histnav's environment protocol (docs/env-protocol.md).

- `histnav_env.protocol`: framing, the messages, the `Env` base class an environment
  implements (`hello`, `episodes`, `reset`, `step`) and `serve`, which answers histnav's
  requests on stdin/stdout.
- `histnav_env.reference`: a small room world in numpy that serves semantics too, so
  histnav's simulated oracles run against it (`python -m histnav_env.reference`).
- `histnav_env.habitat`: the Habitat bridge: pure conversions (tested here) and the thin
  glue that calls habitat-lab (not run here: habitat-sim does not install on this machine).
"""

from .protocol import PROTOCOL_VERSION, Env, serve  # noqa: F401

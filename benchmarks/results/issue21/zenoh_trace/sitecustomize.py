"""With TAMP_ZLOG set, the router and the recorder turn on zenoh's own logging (RUST_LOG) for run.sh."""
import os
import sys

if os.environ.get("TAMP_ZLOG") and ("router" in sys.argv or "record" in sys.argv):
    import zenoh
    zenoh.init_log_from_env_or("error")

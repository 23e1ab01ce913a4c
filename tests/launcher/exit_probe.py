"""A role for the launcher tests that ends as its argument says."""

import sys
import time

what = sys.argv[1]
if what.startswith("exit:"):
    sys.exit(int(what.split(":")[1]))
if what == "raise":
    raise ValueError("probe failed on purpose")
if what == "message":
    sys.exit("a role's own error message")
if what == "sleep":
    time.sleep(60)
if what == "finalize":
    import atexit
    import threading

    atexit.register(lambda: print("atexit ran", flush=True))
    threading.Thread(target=lambda: (time.sleep(0.3), print("thread finished", flush=True))).start()

"""A child for tests/unit/test_restart.py: prints a line, waits 0.2 s, exits with the code given."""
import sys
import time

if __name__ == "__main__":
    code = int(sys.argv[1])
    print(f"exiting with {code}", flush=True)
    time.sleep(0.2)
    raise SystemExit(code)

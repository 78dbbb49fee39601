"""Runs mujax's command line (``mujax.cli.main``) for a fixed wall-clock budget and prints its
counters, for ``bench.py peers``. Run by the side environment's Python, never imported by
offzero: ``python mujax_driver.py BUDGET_S [mujax arguments ...]``.

mujax's learner, actor and evaluator share one ``Counter`` (``learner_steps``: gradient steps;
``actor_steps``: training env steps summed over the sub-envs; ``evaluator_steps`` apart). The
driver wraps ``Learner.__init__`` to keep the learner (and through it the counter) and
``Learner.step`` to note the first learner step (its jit compile included), and prints one line
``PEERS {json}`` at the first learner step, every ``EVERY_S`` seconds, at the budget (then
SIGTERM: mujax's own handler stops the run gracefully) and at exit. ``t`` is seconds since this
process started.
"""

import json
import os
import signal
import sys
import threading
import time

T0 = time.perf_counter()
EVERY_S = 10.0


def emit(event: str, learner) -> None:
    counts = {} if learner is None else learner._counter.get()
    record = {"event": event, "t": round(time.perf_counter() - T0, 3),
              "learner_steps": 0 if learner is None else int(learner.learn_steps),
              "actor_steps": int(counts.get("actor_steps", 0)),
              "evaluator_steps": int(counts.get("evaluator_steps", 0)),
              "actor_episodes": int(counts.get("actor_episodes", 0))}
    print("PEERS " + json.dumps(record), flush=True)


def main(argv: list[str]) -> None:
    budget = float(argv[0])
    import mujax
    import mujax.cli
    from mujax.learner import Learner

    print("PEERS " + json.dumps({"event": "imported", "t": round(time.perf_counter() - T0, 3),
                                 "mujax": mujax.__version__}), flush=True)
    held: dict = {}
    init, step = Learner.__init__, Learner.step

    def noting_init(self, *args, **kwargs):
        init(self, *args, **kwargs)
        held["learner"] = self

    def noting_step(self, batch):
        step(self, batch)
        if self.learn_steps == 1:
            emit("first_learner_step", self)

    Learner.__init__, Learner.step = noting_init, noting_step

    def at_budget():
        emit("budget", held.get("learner"))
        os.kill(os.getpid(), signal.SIGTERM)

    def every():
        while True:
            time.sleep(EVERY_S)
            emit("sample", held.get("learner"))

    timer = threading.Timer(max(0.0, budget - (time.perf_counter() - T0)), at_budget)
    timer.daemon = True
    timer.start()
    threading.Thread(target=every, daemon=True).start()
    mujax.cli.main(argv[1:])
    emit("exit", held.get("learner"))


if __name__ == "__main__":
    main(sys.argv[1:])

"""Event model of a fresh 40 s run (issue 15, goal 3): the loop (a step costs S us) and one
helper (a flat map costs C us) filling the table's 256-point chunks.

Designs: ``front`` (the helper fills from the start; the loop evaluates on the fly, twice
per sample, where the helper holds its chunk), ``back`` (the helper fills from the end, the
loop fills its own chunks), ``steal`` (control/table.rs: ``front``, but the loop fills the
last unclaimed chunk instead of evaluating on the fly). No page faults, no scheduling.
``python benches/fresh_model.py S C`` prints each design's time and map counts.
"""
import sys

N = 40_001
CHUNK = 256
NCH = (N + CHUNK - 1) // CHUNK
UNCLAIMED, HELD, DONE = 0, 1, 2


def size(j):
    return min(CHUNK, N - j * CHUNK)


def run(design, s, c, start=20.0):
    """(ms, maps on the fly, maps the loop filled at its chunk, maps it filled from the back)."""
    state = [UNCLAIMED] * NCH
    until = [0.0] * NCH
    helper = {"t": start, "front": 0, "back": NCH - 1}

    def claim_for_helper(j, t):
        state[j], until[j] = HELD, t + size(j) * c
        helper["t"] = until[j]

    def advance_helper(now):
        # The helper claims chunks while its clock is behind the loop's.
        while helper["t"] <= now:
            key, step = ("back", -1) if design == "back" else ("front", 1)
            while 0 <= helper[key] < NCH and state[helper[key]] != UNCLAIMED:
                helper[key] += step
            if not 0 <= helper[key] < NCH:
                helper["t"] = float("inf")
                return
            claim_for_helper(helper[key], helper["t"])

    t, fly, own, stolen = 0.0, 0, 0, 0
    for k in range(N):
        j = k // CHUNK
        advance_helper(t)
        while True:
            if state[j] == HELD and until[j] <= t:
                state[j] = DONE
            if state[j] == DONE:
                t += s
                break
            if state[j] == UNCLAIMED:
                state[j] = DONE
                t += size(j) * c
                own += size(j)
                continue
            last = next((i for i in range(NCH - 1, j, -1) if state[i] == UNCLAIMED), None)
            if design == "steal" and last is not None:
                state[last] = DONE
                t += size(last) * c
                stolen += size(last)
                advance_helper(t)
                continue
            fly += 2  # the law's map and the recorded desired position's
            t += s + 2 * c
            break
    return t / 1000, fly, own, stolen


def main():
    s, c = float(sys.argv[1]), float(sys.argv[2])
    for d in ("front", "back", "steal"):
        ms, fly, own, stolen = run(d, s, c)
        print(f"{d:5s} {ms:.1f} ms: {fly} maps on the fly, {own} filled at the loop's chunk, {stolen} from the back")
    print(f"loop alone {N * s / 1000:.1f} ms, maps alone {N * c / 1000:.1f} ms, both halved {N * (s + c) / 2000:.1f} ms")


if __name__ == "__main__":
    main()

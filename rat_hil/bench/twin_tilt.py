"""Print TWIN_TILT (calibration/refine.py) measured on an error-free SITL in this process:
`python -m rat_hil.bench.twin_tilt` (after a change of the twin's legs or servos)."""

from __future__ import annotations


def main() -> None:
    import threading

    from calibration.refine import twin_model
    from rat_hil.sim.sitl import Sitl, SitlOptions

    sitl = Sitl(SitlOptions(terrain="plane"))
    path = sitl.open_pty()
    thread = threading.Thread(target=sitl.run, daemon=True)
    thread.start()
    try:
        model = twin_model(path)
    finally:
        sitl.stop()
        thread.join(10)
        sitl.close()
    print("TWIN_TILT = {")
    for k, v in model.items():
        print(f"    {k}: (" + ", ".join(f"({a:.5f}, {b:.5f})" for a, b in v) + "),")
    print("}")


if __name__ == "__main__":
    main()

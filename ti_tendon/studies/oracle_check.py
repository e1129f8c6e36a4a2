"""The kernel's finger cases against the fine oracle (`ti_tendon.oracle.fine`):
``python -m ti_tendon.studies.oracle_check [case indices]`` solves the default
variant's 24 cases with the kernel (`studies.sensitivity`) and checks those
named (default all) with `NetworkCheck` — one line per case and check, then
the worst values (docs/engine.md, "The last 1e-3 against an oracle")."""
from __future__ import annotations

import sys

from ..oracle.fine import NetworkCheck


def main(argv=None) -> int:
    """Solve the default variant's 24 finger cases with the kernel and check
    those named by index (default all): one line per case and check, then the
    worst values."""
    from .. import finger
    from .sensitivity import build_cases, solve_cases

    argv = sys.argv[1:] if argv is None else argv
    built = build_cases([finger.DEFAULT_VARIANT], finger.POSTURES)
    results = solve_cases(built)
    cases = [(c, results[key], b) for key, (cs, _) in built.items() for b, c in enumerate(cs)]
    worst = dict(rc_dT=0.0, rc_res=0.0, os_dT=0.0, os_dx=0.0, os_res=0.0, T_err=0.0)
    for index in [int(a) for a in argv] or range(len(cases)):
        case, result, b = cases[index]
        check = NetworkCheck(result, b)
        rc = check.residual_check()
        os_ = check.outer_solve()
        pull = max([*rc["pull"].values(), *os_["pull"].values(), 0.0]) / rc["tmax"]
        print(f"[{index:2d}] {'-'.join(case[k] for k in ('topology', 'insertion', 'posture', 'loading'))}"
              f"  Tmax={rc['tmax']:.1f} N\n"
              f"  residual check: dT/Tmax={rc['dT']:.2e} ({rc['dT_worst']}) "
              f"max|dL|={rc['dL']:.2e} mm residual/Tmax={rc['residual']:.2e} "
              f"({rc['residual_node']}) oracle L_err={rc['L_err']:.1e} mm "
              f"T_err/Tmax={rc['T_err']:.1e} {rc['seconds']:.1f} s\n"
              f"  outer solve:    dT/Tmax={os_['dT']:.2e} ({os_['dT_worst']}) "
              f"max|dx|={os_['dx']:.2e} mm ({os_['dx_node']}) "
              f"residual/Tmax={os_['residual']:.1e} newton steps={len(os_['newton'])} "
              f"min_gap_free={os_['min_gap_free']:.1e} mm max pull/Tmax={pull:.1e} "
              f"T_err/Tmax={os_['T_err']:.1e} {os_['seconds']:.1f} s", flush=True)
        for key, value in (("rc_dT", rc["dT"]), ("rc_res", rc["residual"]), ("os_dT", os_["dT"]),
                           ("os_dx", os_["dx"]), ("os_res", os_["residual"]),
                           ("T_err", max(rc["T_err"], os_["T_err"]))):
            worst[key] = max(worst[key], value)
    print(f"worst: residual check dT/Tmax={worst['rc_dT']:.2e} residual/Tmax={worst['rc_res']:.2e}"
          f"; outer solve dT/Tmax={worst['os_dT']:.2e} max|dx|={worst['os_dx']:.2e} mm "
          f"residual/Tmax={worst['os_res']:.1e}; oracle T_err/Tmax={worst['T_err']:.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

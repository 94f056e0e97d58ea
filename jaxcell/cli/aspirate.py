"""``jaxcell aspirate``: micropipette aspiration of a cell under a step suction."""

from .options import add_material_arguments, add_run_arguments, material_from_args, positive, positive_int, tension_law
from .output import provenance, write_csv, write_json


def add_parser(subparsers):
    p = subparsers.add_parser("aspirate", help="micropipette aspiration under a step suction (thesis Table I geometry; G = 14.25 Pa)",
                              description="Aspirate a cell into a micropipette under a step suction and print the aspirated "
                                          "length L(t) (defaults: Dong's Maxwell cell, G = 14.25 Pa, mu = 15 Pa s, "
                                          "gamma = 31 pN/um, dp = 19.6 Pa, the thesis's Table I geometry).")
    add_material_arguments(p)
    p.add_argument("--dp", type=positive("dp"), default=19.6, help="suction pressure, Pa (default 19.6)")
    p.add_argument("--t-end", type=positive("t-end"), default=1.0, help="end time, s (default 1)")
    p.add_argument("--outputs", type=positive_int("outputs"), default=20, help="output intervals (default 20)")
    p.add_argument("--cell-radius", type=positive("cell radius"), default=4.27, help="um (default 4.27)")
    p.add_argument("--pipette-radius", type=positive("pipette radius"), default=2.14, help="inner radius, um (default 2.14)")
    p.add_argument("--wall-thickness", type=positive("wall thickness"), default=0.43, help="um (default 0.43; tip radius half of it)")
    add_run_arguments(p, refinement=4, json_help="print one JSON object (time_s, length_um, ...)", out_help="write L(t) and d(t) as CSV (atomically)")
    p.set_defaults(func=run)
    return p


def late_rate(t, length):
    """The least-squares slope of L(t) over the second half of the run (um/s); nan with fewer
    than two outputs there."""
    import numpy as np

    t, length = np.asarray(t), np.asarray(length)
    half = t >= 0.5 * t[-1]
    return float(np.polyfit(t[half], length[half], 1)[0]) if half.sum() >= 2 else float("nan")


def run(args) -> int:
    import numpy as np

    from ..flow.entry import laplace_threshold
    from ..problems.aspiration import aspirate, aspiration_problem
    from ..problems.transient import StepController

    setup = aspiration_problem(
        material_from_args(args),
        tension=args.gamma,
        tension_law=tension_law(args),
        cell_radius=args.cell_radius,
        pipette_radius=args.pipette_radius,
        wall_thickness=args.wall_thickness,
        refinement=args.refinement,
    )
    times = np.linspace(0.0, args.t_end, args.outputs + 1)
    res = aspirate(setup, args.dp, times, controller=StepController(rtol=args.rtol))
    rows = {
        "time_s": np.asarray(res.time_s).tolist(),
        "length_um": np.asarray(res.length_um).tolist(),
        "displacement_um": np.asarray(res.displacement_um).tolist(),
        "contact_force_pN": np.asarray(res.contact_force_pN).tolist(),
        "volume_change": np.asarray(res.volume_change).tolist(),
    }
    rate = late_rate(rows["time_s"], rows["length_um"])
    prov = provenance(args)
    if args.out:
        write_csv(args.out, rows, formats={"volume_change": ".3e"}, provenance=prov)
    if args.plot:
        from ..plot import curve_figure

        curve_figure(args.plot, rows["time_s"], {"L (aspirated length)": rows["length_um"], "d (far pole)": rows["displacement_um"]},
                     xlabel="time (s)", ylabel="um", title=f"aspiration at {args.dp:g} Pa")
    summary = {
        "problem": "aspiration",
        "model": args.model,
        "tension_law": tension_law(args),
        "dp_Pa": args.dp,
        "gamma_pN_per_um": args.gamma,
        "jump_um": rows["length_um"][0],
        "flow_rate_um_per_s": rate,
        "dp_crit_Pa": laplace_threshold(args.gamma, args.pipette_radius, args.cell_radius),
    }
    if args.json:
        write_json(None, {**summary, **rows}, provenance=prov)
        return 0
    print(
        f"Aspiration: {args.model}, dp = {args.dp} Pa, gamma = {args.gamma} pN/um, cell {args.cell_radius} um, "
        f"pipette {args.pipette_radius} um (Eq. 2.1 threshold {summary['dp_crit_Pa']:.3f} Pa)"
    )
    print(f"{'t (s)':>8} {'L (um)':>9} {'d (um)':>9} {'contact (pN)':>13}")
    for a, b, c, d in zip(rows["time_s"], rows["length_um"], rows["displacement_um"], rows["contact_force_pN"]):
        print(f"{a:8.3f} {b:9.4f} {c:9.4f} {d:13.2f}")
    print(f"jump {summary['jump_um']:.4f} um; flow rate over the second half {rate:.4f} um/s")
    return 0

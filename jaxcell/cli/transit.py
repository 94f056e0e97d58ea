"""``jaxcell transit``: a cell carried by plasma flow through a capillary constriction."""

from .options import add_material_arguments, material_from_args, nonnegative, positive, positive_int, tension_law
from .output import provenance, write_csv, write_json


def add_parser(subparsers):
    p = subparsers.add_parser("transit", help="a cell carried by plasma flow through a capillary constriction (thesis Eq. 3.1)",
                              description="Carry a cell by plasma flow through a capillary constriction and print its transit "
                                          "time (defaults: Dong's Maxwell cell, G = 14.25 Pa, mu = 15 Pa s, gamma = 31 pN/um, "
                                          "dp = 28 Pa over the segment).")
    add_material_arguments(p)
    p.add_argument("--dp", type=positive("dp"), default=28.0, help="pressure drop over the segment, Pa (default 28)")
    p.add_argument("--rmin", type=positive("rmin"), default=2.5, help="minimum constriction radius, um (default 2.5)")
    p.add_argument("--a", type=positive("a"), default=8.0, help="constriction radius of curvature, um (default 8)")
    p.add_argument("--cell-radius", type=positive("cell radius"), default=4.0, help="um (default 4)")
    p.add_argument("--capillary-radius", type=positive("capillary radius"), default=None,
                   help="straight capillary radius, um (default 1.5 x the cell radius)")
    p.add_argument("--delta", type=nonnegative("delta"), default=0.1, help="contact surface inside the wall, um (default 0.1)")
    p.add_argument("--refinement", type=positive_int("refinement"), default=2, help="mesh refinement level (default 2)")
    p.add_argument("--max-steps", type=positive_int("max steps"), default=5000, help="step limit (default 5000)")
    p.add_argument("--step", type=positive("step"), default=None, help="target cell displacement per step, um (default cell radius / 40)")
    p.add_argument("--march", choices=("host", "compiled"), default="host",
                   help="host: a compiled step at a time, with a progress bar (default); compiled: the whole march as one "
                        "compiled loop, the same steps, faster, no progress bar")
    p.add_argument("--json", action="store_true", help="print one JSON object (transit_time_s, T_star, G_star, R_star, a_star, dp_eff_Pa, ...)")
    p.add_argument("--out", help="write the edges' positions and the tip velocity as CSV (atomically)")
    p.add_argument("--plot", help="draw the edges' positions against time into this PNG file (needs matplotlib)")
    p.add_argument("--snapshots", help="draw six snapshots of the cell in the capillary into this PNG file")
    p.add_argument("--animate", help="write an animated GIF of the transit to this file")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    import numpy as np

    from .._progress import progress_bar
    from ..flow.transit import transit

    material = material_from_args(args)
    capillary = args.capillary_radius if args.capillary_radius is not None else 1.5 * args.cell_radius
    bar = progress_bar(unit="step", desc="transit") if args.march == "host" else None
    try:
        res = transit(material, tension=args.gamma, pressure_drop=args.dp, capillary_radius=capillary, min_radius=args.rmin,
                      curvature_radius=args.a, cell_radius=args.cell_radius, delta=args.delta, refinement=args.refinement,
                      max_steps=args.max_steps, target_displacement=args.step, progress=bar, march=args.march,
                      tension_law=tension_law(args))
    finally:
        if bar is not None:
            bar.close()
    from ..flow.entry import laplace_threshold

    dp_crit = laplace_threshold(args.gamma, args.rmin, args.cell_radius)
    dp_eff = args.dp - dp_crit
    prov = provenance(args)
    if args.out:
        write_csv(args.out, {"time_s": res.times, "front_z_um": res.front_z, "rear_z_um": res.rear_z,
                             "tip_velocity_um_per_s": res.tip_velocity}, provenance=prov)
    if args.plot:
        from ..plot import curve_figure

        curve_figure(args.plot, res.times, {"leading edge": res.front_z, "trailing edge": res.rear_z}, xlabel="time (s)",
                     ylabel="z (um)", title=f"transit: constriction from z = {-res.outlet_z:.3g} to {res.outlet_z:.3g} um")
    if args.snapshots or args.animate:
        from ..contact.obstacles import Constriction
        from ..plot import transit_animation, transit_snapshots

        surface = Constriction(args.rmin, args.a, capillary, args.delta)

        def wall(z):
            return np.asarray(surface.wall_radius(np.asarray(z, dtype=float)))

        title = f"transit {res.transit_time_s:.3g} s" if res.completed else "transit not completed"
        if args.snapshots:
            transit_snapshots(args.snapshots, res, wall, title=title)
        if args.animate:
            transit_animation(args.animate, res, wall)
    summary = {
        "problem": "transit", "model": args.model, "tension_law": tension_law(args), "completed": bool(res.completed),
        "transit_time_s": res.transit_time_s if res.completed else None,
        "T_star": res.transit_time_s * dp_eff / args.mu if res.completed else None,
        "G_star": args.G / dp_eff if dp_eff > 0 else None, "R_star": args.rmin / args.cell_radius,
        "a_star": args.a / args.cell_radius, "dp_eff_Pa": dp_eff, "dp_crit_Pa": dp_crit,
        "capillary_radius_um": capillary, "min_gap_um": res.min_gap_um,
        "volume_change": float(np.max(np.abs(res.volumes / res.volumes[0] - 1.0))), "steps": int(len(res.times) - 1),
    }
    if args.json:
        write_json(None, summary, provenance=prov)
    else:
        state = f"transit time {res.transit_time_s:.4g} s" if res.completed else "the cell did not leave the constriction"
        print(f"Transit: {args.model} (G {args.G} Pa, mu {args.mu} Pa s, gamma {args.gamma} pN/um), dp {args.dp} Pa, "
              f"R_min {args.rmin} um, a {args.a} um: {state}; dp_eff {dp_eff:.4g} Pa, {summary['steps']} steps")
    return 0 if res.completed else 1

"""The Robustness view: a Monte Carlo of the current gains on perturbed plants; a click plays a sample.

The sweep is :func:`rip_dash.sweeps.robustness.robustness_run`'s
(a :class:`~rip_dash.sweeps.robustness.MonteCarlo` of the designs on screen, run on the
scenario on screen without its tap, streamed on the session's sweep job, then
:func:`~rip_dash.sweeps.robustness.summarise`); the figures are
:func:`rip_dash.figures.analysis.robustness_figures`. A click on a sample of the scatter
(or typing ``'fsf #12'`` in the "MC sample" box) replays that run exactly as the sweep ran
it (:func:`rip_dash.sweeps.engine.simulate_run`) and plays it on the rig, until the next change.
The rig keeps the nominal arm and pendulum lengths.
"""

from __future__ import annotations

from typing import Any

import viser

from rip_dash.sim.simulate import SimSpec
from rip_dash.sweeps.engine import Outcomes, simulate_run
from rip_dash.sweeps.robustness import STABILISERS, MonteCarlo, RobustnessError, RobustnessRun, summarise
from rip_dash.ui.analysis.analysis_view import AnalysisView, OnPlots, check_dashboard
from rip_dash.ui.analysis.plot_clicks import click_meta, parse_sample
from rip_dash.ui.analysis.sweep_job import SweepJob
from rip_dash.ui.analysis.sweep_widgets import ClickBox, SessionLink, SweepPanel, sweep_spec
from rip_dash.ui.panel.controls import CONTROLLERS
from rip_dash.ui.results.state import Results

__all__ = ["DEFAULT_SAMPLES", "DEFAULT_TOLERANCE", "MAX_SAMPLES", "SAMPLE_LABEL", "RobustnessView"]

DEFAULT_SAMPLES = 500
DEFAULT_TOLERANCE = 20.0  # [%]
MAX_SAMPLES = 20_000  # per controller in the dashboard: 60,000 runs, ~30 s
SAMPLE_LABEL = "MC sample"


def _whole(x: Any) -> Any:
    """``x`` as an int when it is a whole float (a number box sends floats); else as it came."""
    if isinstance(x, float) and x.is_integer():
        return int(x)
    return x


class RobustnessView(AnalysisView[MonteCarlo, tuple[RobustnessRun, dict[str, Any]]]):
    """Widgets and behaviour of the Robustness tab (build inside the tab)."""

    def __init__(
        self, gui: viser.GuiApi, tab: Any, job: SweepJob, link: SessionLink, on_plots: OnPlots
    ) -> None:
        super().__init__(gui, tab, job, link, on_plots)
        gui.add_markdown(
            "Will these gains work on a rig that is not the model? Each sample draws every plant "
            "parameter but g uniformly within ±tolerance of nominal and runs the gains designed on "
            "the nominal plant, on the scenario shown."
        )
        self.tolerance = gui.add_number("tolerance [%]", DEFAULT_TOLERANCE, min=0.0, max=99.0, step=1.0)
        self.samples = gui.add_number("samples", DEFAULT_SAMPLES, min=1, max=MAX_SAMPLES, step=1)
        self.seed = gui.add_number("seed", 0, min=0, max=2**32 - 1, step=1)
        self.controllers = {c: gui.add_checkbox(CONTROLLERS[c], True) for c in STABILISERS}
        self.panel = SweepPanel(gui, "Run the Monte Carlo", self.run, link.flush)
        self.sample = ClickBox(
            gui,
            SAMPLE_LABEL,
            "Click a sample in the scatter, or type 'lqr #12': that run plays on the rig.",
            self.act,
            self.panel.say,
        )
        self.plots: dict[str, Any] = {}
        self.result: RobustnessRun | None = None  #: the sweep shown

    # ------------------------------------------------------------------ run
    def inputs(self) -> dict[str, Any]:
        """The widgets' values, as the Run button reads them."""
        return {
            "controllers": tuple(c for c, box in self.controllers.items() if box.value),
            "samples": _whole(self.samples.value),
            "tolerance": self.tolerance.value,
            "seed": _whole(self.seed.value),
        }

    def check(self, inputs: dict[str, Any], spec: SimSpec) -> None:
        """The dashboard's limits (:meth:`check_limits`, then the runs' estimated time)."""
        samples = inputs["samples"]
        self.check_limits(samples, inputs["seed"])
        if isinstance(samples, int) and inputs["controllers"]:
            check_dashboard(samples * len(inputs["controllers"]), spec, MAX_SAMPLES * len(STABILISERS))

    def build(self, results: Results, inputs: dict[str, Any]) -> MonteCarlo:
        return self.recipe(results, **inputs)

    @staticmethod
    def recipe(
        results: Results, controllers: tuple[str, ...], samples: Any, tolerance: Any, seed: Any
    ) -> MonteCarlo:
        """The :class:`~rip_dash.sweeps.robustness.MonteCarlo` of the results on screen (checked by it)."""
        RobustnessView.check_limits(samples, seed)
        return MonteCarlo(results.designs, sweep_spec(results), controllers, samples, tolerance, seed)

    @staticmethod
    def check_limits(samples: Any, seed: Any) -> None:
        """The dashboard's own limits on a Monte Carlo (the engine checks the rest).

        Raises
        ------
        RobustnessError
            More than :data:`MAX_SAMPLES` samples, or a seed of 2**32 or more.
        """
        if isinstance(samples, int) and samples > MAX_SAMPLES:
            raise RobustnessError(f"at most {MAX_SAMPLES:,} samples in the dashboard, got {samples:,}")
        if isinstance(seed, int) and seed >= 2**32:
            raise RobustnessError(f"seed must be below 2**32 in the dashboard, got {seed}")

    def make_plots(self) -> None:
        import plotly.graph_objects as go  # only now: a tab that never runs never loads plotly

        for key, aspect in (("success", 0.45), ("histograms", 0.45), ("scatter", 0.5)):
            self.plots[key] = self.gui.add_plotly(go.Figure(), aspect=aspect, visible=False)

    def finish(self, mc: MonteCarlo, outcomes: Outcomes) -> tuple[RobustnessRun, dict[str, Any]]:
        from rip_dash.figures.analysis import robustness_figures

        run = RobustnessRun(mc, outcomes, summarise(mc, outcomes))
        figs = robustness_figures(mc, outcomes, run.summary)
        figs["scatter"].update_layout(meta=click_meta(SAMPLE_LABEL, "sample"))
        return run, figs

    def present(self, done: tuple[RobustnessRun, dict[str, Any]]) -> None:
        run, figs = done
        self.panel.progress.visible = False
        rates = " · ".join(
            f"{CONTROLLERS[c]} {100 * run.summary[c]['success_rate']:.1f} %" for c in run.mc.controllers
        )
        self.panel.say(
            f"✔ caught on {rates} of {run.mc.samples:,} plants within ±{run.mc.tolerance:g} %. "
            "Click a sample (× failed) to play it on the rig."
        )
        with self._lock:  # last: a click sees the sweep once its message is out (it writes its own)
            self.result = run
            for key, handle in self.plots.items():
                handle.figure = figs[key]
                handle.visible = True

    # ------------------------------------------------------------------ results and clicks
    def show(self, results: Results) -> None:
        """A new result (the worker's thread): say when the Monte Carlo shown is stale."""
        run = self.result
        if run is None:
            return
        mc = run.mc
        if (mc.designs.params, mc.designs.spec, mc.spec) != (
            results.params,
            results.designs.spec,
            sweep_spec(results),
        ):
            self.panel.say("The inputs changed since this Monte Carlo: press the button to run it again.")

    def act(self, text: str) -> str:
        """Play sample ``'controller #n'`` of the Monte Carlo shown on the rig."""
        run = self.result
        if run is None:
            raise RobustnessError("run the Monte Carlo first, then click a sample")
        mc = run.mc
        name, sample = parse_sample(text, mc.controllers, mc.samples)
        c = mc.controllers.index(name)
        i = sample * len(mc.controllers) + c
        sample_run = mc.run(i)
        replay = simulate_run(sample_run)
        self.link.play(name, replay, sample_run.params)  # the rig drawn to the sample's r and L
        ok = bool(run.outcomes.success[i])
        dev = dict(zip(mc.vary or (), mc.deviations()[sample].tolist(), strict=True))
        top = sorted(dev, key=lambda k: -abs(dev[k]))[:3]
        plant = ", ".join(f"{k} {dev[k]:+.0f} %" for k in top)
        self.panel.say(
            f"▶ {CONTROLLERS[name]} sample #{sample} ({'caught' if ok else 'not caught'}) on the rig; "
            f"its largest deviations: {plant}. The next change shows the nominal runs again."
        )
        return f"{CONTROLLERS[name]} #{sample}"

    def close(self) -> None:
        self.sample.close()

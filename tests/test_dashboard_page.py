"""DashboardUI in headless Chromium, without a stack: what only a live page shows."""
import numpy as np
import pytest

pytest.importorskip("playwright")
viser = pytest.importorskip("viser")

from dashboards import browser as B  # noqa: E402
from dashboards.model import PLOTS, DashboardModel  # noqa: E402
from dashboards.ui import Controls, DashboardUI  # noqa: E402
from nodes.probe import free_port  # noqa: E402

pytestmark = pytest.mark.browser


def test_plots_that_get_their_first_data_on_an_open_page_draw_it():
    """viser's uPlot, once given empty data, stays blank on a page that is open when data arrives; the
    dashboard pushes nothing until a page opens, so every plot's first data arrives that way."""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    t = [100.0]
    model = DashboardModel(tip_fn=None)
    controls = Controls(estop=lambda on: "", set_instruction=lambda text: "", reset_cache=lambda: "")
    ui = DashboardUI(server, model, controls, clock=lambda: t[0])
    try:
        with B.open_page(f"http://127.0.0.1:{server.get_port()}", scale=0.5) as page:
            # the plots are on the page, empty, before any data
            B.wait_for(lambda: page.locator(".uplot").count() == len(PLOTS), 60, what="the plots on the page")
            for k in range(40):
                t[0] += 0.1
                model.on_executor_status({"loop_hz": 200.0 + 5 * np.sin(k), "tracking_error": 0.002}, t[0])
            ui.refresh()
            names = list(PLOTS)
            fed = [names.index("executor_hz"), names.index("tracking_mrad")]
            B.wait_for(lambda: all(n > 20 for n in np.take(B.plot_line_pixels(page), fed)), 60,
                       what="lines in the two plots with data")
            pixels = B.plot_line_pixels(page)
            assert all(pixels[i] == 0 for i in range(len(PLOTS)) if i not in fed), pixels  # no data, no line
    finally:
        server.stop()

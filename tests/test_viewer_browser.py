"""The viewer's page in a real browser: Debian's Chromium driven by
Playwright scrubs the episodes a real `showharness view` process serves and
reads what it shows."""

import base64
import json
import os

import cv2
import numpy as np
import pytest

pytest.importorskip("fastapi", reason='view needs pip install -e ".[gumi]"')
sync_api = pytest.importorskip("playwright.sync_api", reason="make test installs Playwright")

from showharness_drake.data.episodes import read_episode  # noqa: E402

import viewer_helpers as helpers  # noqa: E402
from gumi_helpers import CHROMIUM, launch_chromium  # noqa: E402

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not os.path.exists(CHROMIUM),
                                 reason=f"{CHROMIUM} missing: `make test` installs Debian's chromium")]
WAIT = 60_000          # ms


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    root = tmp_path_factory.mktemp("run")
    helpers.record_vlm(root / "episodes" / "vlm")
    helpers.record_interrupted(root / "episodes" / "interrupted")
    with helpers.running_view(root, "--no-open") as (url, _):
        with sync_api.sync_playwright() as playwright:
            browser = launch_chromium(playwright)
            yield root, url, browser
            browser.close()


def _shown_pixels(page, view: str) -> np.ndarray:
    """The RGB pixels the page's <img> of `view` holds, drawn onto a canvas."""
    data_url = page.eval_on_selector(f"#view-{view} img", """img => {
        const canvas = document.createElement('canvas');
        canvas.width = img.naturalWidth; canvas.height = img.naturalHeight;
        canvas.getContext('2d').drawImage(img, 0, 0);
        return canvas.toDataURL('image/png'); }""")
    png = np.frombuffer(base64.b64decode(data_url.split(",", 1)[1]), np.uint8)
    return cv2.cvtColor(cv2.imdecode(png, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def _frames_loaded(page, views) -> None:
    page.wait_for_function(
        "views => views.every(v => { const img = document.querySelector(`#view-${v} img`);"
        " return img.complete && img.naturalWidth > 0; })", arg=views, timeout=WAIT)


def test_scrubbing_to_a_step_shows_its_frames_reasoning_and_call(served):
    root, url, browser = served
    episode = read_episode(root / "episodes" / "vlm")
    page = browser.new_page()
    page.goto(url)
    page.wait_for_function("document.body.dataset.loaded === 'list'", timeout=WAIT)
    page.click("text=episodes/vlm")
    page.wait_for_function("document.body.dataset.loaded === 'episode'", timeout=WAIT)
    assert page.inner_text("#instruction") == episode.instruction
    page.keyboard.press("ArrowRight")                      # the arrow keys scrub
    page.wait_for_function("document.body.dataset.step === '1'", timeout=WAIT)
    _frames_loaded(page, episode.views)
    for view in episode.views:                             # every view's frame of that step
        assert page.is_hidden(f"#view-{view} .missing")
        difference = np.abs(_shown_pixels(page, view).astype(int) - episode.frame(1, view))
        assert difference.mean() < 1.0, view
    assert page.inner_text("#reasoning") == helpers.ANSWERS[1]["reasoning"]
    assert json.loads(page.inner_text("#calls pre.answer")) == helpers.ANSWERS[1]
    assert page.inner_text("#rows tr td:nth-child(2)").startswith("MV_LEFT")
    assert page.inner_text("#rows tr td:nth-child(3)") == episode.steps[1]["status"]
    page.click("#calls summary")                           # the prompt, unfolded
    assert episode.calls[1]["request"]["prompt"] in page.inner_text("#calls pre.prompt")
    page.fill("#slider", "0")                              # and so does the slider
    page.wait_for_function("document.body.dataset.step === '0'", timeout=WAIT)
    _frames_loaded(page, episode.views)
    assert np.abs(_shown_pixels(page, "wrist").astype(int) - episode.frame(0, "wrist")).mean() < 1.0
    assert page.inner_text("#reasoning") == helpers.ANSWERS[0]["reasoning"]
    page.keyboard.press("End")                             # the end: the final frames
    page.wait_for_function("document.body.dataset.step === 'end'", timeout=WAIT)
    _frames_loaded(page, episode.views)
    assert np.abs(_shown_pixels(page, "wrist").astype(int) - episode.final_frame("wrist")).mean() < 1.0
    page.close()


def test_an_interrupted_episode_says_so_and_has_no_final_frame(served):
    root, url, browser = served
    page = browser.new_page()
    page.goto(url + "?episode=episodes/interrupted&step=1")
    page.wait_for_function("document.body.dataset.loaded === 'episode'", timeout=WAIT)
    assert page.evaluate("document.body.dataset.step") == "1"
    assert "interrupted" in page.inner_text("#badge-status")
    page.keyboard.press("End")
    page.wait_for_function("document.body.dataset.step === 'end'", timeout=WAIT)
    assert "no final frame" in page.inner_text("#view-wrist .missing")
    assert page.is_hidden("#view-wrist img")
    page.close()

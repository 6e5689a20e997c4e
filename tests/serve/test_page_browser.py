"""The web page in real headless Chromium against the real server (``python -m simview serve``).

A photo goes in through the page's file input, exactly as a person's would; the checks read what
the page shows: the named instance, the stored crops, the highlighted floor-plan map, the "not
sure" state, the error message, keyboard focus, and the layout at phone width.
"""

from __future__ import annotations

import base64
import io
import shutil
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import page_helpers
import pytest
from page_helpers import TinyHome, browser, build_home, chromium_or_skip, serve
from PIL import Image
from selenium.webdriver.common.by import By
from selenium.webdriver.common.keys import Keys
from selenium.webdriver.remote.webdriver import WebDriver
from selenium.webdriver.support.ui import Select, WebDriverWait

# these build a home with the real encoder, start the server and a browser: about 20 s together
slow = pytest.mark.slow

SECOND = "second-home"
WAIT = 30.0  # seconds for a query to come back (the first one warms the encoder up)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Iterator[tuple[str, TinyHome]]:
    chromium_or_skip()
    root = tmp_path_factory.mktemp("page")
    home = build_home(root)
    # a second home (a copy of the memory) so that the page offers a choice
    shutil.copytree(home.mem_dir, root / SECOND)
    with serve([str(home.mem_dir), str(root / SECOND)], home.scene_dir, root) as url:
        yield url, home


@pytest.fixture(scope="module")
def driver(site) -> Iterator[WebDriver]:
    d = browser(1280, 900)
    try:
        yield d
    finally:
        d.quit()


def open_page(driver: WebDriver, url: str) -> None:
    driver.get(url + "/")
    # ready once the homes are loaded: the one home is named on the page
    WebDriverWait(driver, WAIT).until(
        lambda d: (
            d.find_element(By.ID, "one-home").is_displayed()
            or d.find_element(By.ID, "home").is_enabled()
        )
    )


def upload(driver: WebDriver, path: Path) -> None:
    """Choose ``path`` in the photo input (the page asks at once) and wait for the outcome."""
    done = "return Number(document.body.dataset.queries || 0)"
    before = driver.execute_script(done)
    driver.find_element(By.ID, "photo").send_keys(str(path))
    WebDriverWait(driver, WAIT).until(
        lambda d: (
            d.execute_script("return document.body.getAttribute('aria-busy')") == "false"
            and (
                d.find_element(By.ID, "answer").is_displayed()
                or d.find_element(By.ID, "error").is_displayed()
            )
            and d.execute_script(done) > before
        )
    )


def image_loaded(driver: WebDriver, element_id: str) -> bool:
    return bool(
        driver.execute_script(
            "const i = document.getElementById(arguments[0]);"
            "return i.complete && i.naturalWidth > 0;",
            element_id,
        )
    )


def shown_instances(driver: WebDriver) -> list[int]:
    items = driver.find_elements(By.CSS_SELECTOR, "#ranking li")
    return [int(li.get_attribute("data-instance")) for li in items]


@slow
def test_photo_names_its_instance_and_highlights_it_on_the_map(site, driver):
    url, home = site
    table = next(iid for iid, (cat, _) in home.crops.items() if cat == "table")
    _, photo = home.crops[table]
    open_page(driver, url)
    upload(driver, photo)

    assert not driver.find_element(By.ID, "error").is_displayed()
    name = driver.find_element(By.ID, "answer-name").text
    assert name == f"table (instance {table})"
    assert not driver.find_element(By.ID, "unsure").is_displayed()

    # the top three instances, best first, each with a stored crop the server sent
    shown = shown_instances(driver)
    assert len(shown) == 3 and shown[0] == table and len(set(shown)) == 3
    crops = driver.find_elements(By.CSS_SELECTOR, "#ranking li img")
    assert len(crops) == 3
    WebDriverWait(driver, WAIT).until(
        lambda d: all(d.execute_script("return arguments[0].naturalWidth", c) > 0 for c in crops)
    )
    assert all(f"/v1/homes/{home.mem_dir.name}/crops/" in c.get_attribute("src") for c in crops)

    # the map: highlighting the answer, loaded, and the very image the API serves
    src = driver.find_element(By.ID, "map-img").get_attribute("src")
    assert f"highlight={table}" in src
    WebDriverWait(driver, WAIT).until(lambda d: image_loaded(d, "map-img"))
    width = driver.execute_script("return document.getElementById('map-img').naturalWidth")
    png = httpx.get(src, timeout=WAIT)
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    assert Image.open(io.BytesIO(png.content)).width == width
    assert "goal" in driver.find_element(By.ID, "map-caption").text


@slow
def test_show_on_map_is_a_button_the_keyboard_reaches(site, driver):
    url, home = site
    plant = next(iid for iid, (cat, _) in home.crops.items() if cat == "plant")
    open_page(driver, url)

    # Tab from the top: the home, then the photo input, whose label shows the focus ring
    body = driver.find_element(By.TAG_NAME, "body")
    body.send_keys(Keys.TAB)
    assert driver.switch_to.active_element.get_attribute("id") == "home"
    driver.switch_to.active_element.send_keys(Keys.TAB)
    assert driver.switch_to.active_element.get_attribute("id") == "photo"
    ring = driver.execute_script(
        "return getComputedStyle(document.querySelector('label[for=photo]')).outlineStyle"
    )
    assert ring not in ("", "none")

    upload(driver, home.crops[plant][1])
    shown = shown_instances(driver)
    assert shown[0] == plant
    buttons = driver.find_elements(By.CSS_SELECTOR, "#ranking li button")
    assert [b.tag_name for b in buttons] == ["button"] * 3
    # keyboard: focus the second instance's button and press Enter
    buttons[1].send_keys(Keys.ENTER)
    WebDriverWait(driver, WAIT).until(
        lambda d: f"highlight={shown[1]}" in d.find_element(By.ID, "map-img").get_attribute("src")
    )
    WebDriverWait(driver, WAIT).until(lambda d: image_loaded(d, "map-img"))


@slow
def test_choosing_another_home_asks_that_home(site, driver):
    url, home = site
    iid, (category, photo) = next(iter(home.crops.items()))
    open_page(driver, url)
    homes = Select(driver.find_element(By.ID, "home"))
    assert [o.get_attribute("value") for o in homes.options] == [home.mem_dir.name, SECOND]
    assert homes.first_selected_option.get_attribute("value") == home.mem_dir.name
    homes.select_by_value(SECOND)
    upload(driver, photo)
    assert driver.find_element(By.ID, "answer-name").text == f"{category} (instance {iid})"
    assert f"/v1/homes/{SECOND}/map.png" in driver.find_element(By.ID, "map-img").get_attribute(
        "src"
    )
    crops = driver.find_elements(By.CSS_SELECTOR, "#ranking li img")
    assert crops and all(f"/v1/homes/{SECOND}/crops/" in c.get_attribute("src") for c in crops)


@slow
def test_a_dropped_photo_is_asked_about(site, driver):
    url, home = site
    iid, (category, photo) = next(iter(home.crops.items()))
    open_page(driver, url)
    done = "return Number(document.body.dataset.queries || 0)"
    # a real drop event carrying the file, as a desktop browser fires it
    driver.execute_script(
        """const [b64, name] = arguments;
        const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
        const dt = new DataTransfer();
        dt.items.add(new File([bytes], name, { type: "image/png" }));
        const target = document.getElementById("drop");
        for (const type of ["dragenter", "dragover", "drop"]) {
          const init = { bubbles: true, cancelable: true, dataTransfer: dt };
          target.dispatchEvent(new DragEvent(type, init));
        }""",
        base64.b64encode(photo.read_bytes()).decode(),
        photo.name,
    )
    WebDriverWait(driver, WAIT).until(lambda d: d.execute_script(done) > 0)
    assert driver.find_element(By.ID, "answer-name").text == f"{category} (instance {iid})"
    assert "over" not in driver.find_element(By.ID, "drop").get_attribute("class")


@slow
def test_ambiguous_photo_says_not_sure_and_names_both(site, driver):
    url, home = site
    a, b = home.twins
    open_page(driver, url)
    upload(driver, home.ambiguous)

    unsure = driver.find_element(By.ID, "unsure")
    assert unsure.is_displayed()
    text = unsure.text
    assert text.startswith("Not sure")
    assert f"chair (instance {a})" in text and f"bed (instance {b})" in text
    assert set(shown_instances(driver)[:2]) == {a, b}


@slow
def test_non_image_upload_shows_the_servers_error(site, driver, tmp_path):
    url, home = site
    notes = tmp_path / "notes.jpg"  # named like a photo, but it is text
    notes.write_text("shopping list: milk, eggs\n")
    expected = httpx.post(
        f"{url}/v1/homes/{home.mem_dir.name}/query",
        files={"image": (notes.name, notes.read_bytes(), "image/jpeg")},
        timeout=WAIT,
    )
    assert 400 <= expected.status_code < 500
    message = expected.json()["error"]

    open_page(driver, url)
    upload(driver, notes)
    error = driver.find_element(By.ID, "error")
    assert error.is_displayed()
    assert error.text == f"Could not answer: {message}"
    assert error.get_attribute("role") == "alert"
    assert not driver.find_element(By.ID, "answer").is_displayed()
    assert not driver.find_element(By.ID, "map").is_displayed()


@slow
def test_phone_width_has_no_sideways_scroll(site, driver):
    url, home = site
    _, photo = next(iter(home.crops.values()))
    driver.execute_cdp_cmd(
        "Emulation.setDeviceMetricsOverride",
        {"width": 390, "height": 844, "deviceScaleFactor": 1, "mobile": True},
    )
    try:
        open_page(driver, url)
        upload(driver, photo)
        WebDriverWait(driver, WAIT).until(lambda d: image_loaded(d, "map-img"))
        inner, scroll = driver.execute_script(
            "return [window.innerWidth, document.documentElement.scrollWidth]"
        )
        assert inner == 390 and scroll <= inner
        rect = driver.execute_script(
            "return document.getElementById('map-img').getBoundingClientRect().toJSON()"
        )
        assert 0 <= rect["left"] and rect["right"] <= inner  # the map fits the screen
    finally:
        driver.execute_cdp_cmd("Emulation.clearDeviceMetricsOverride", {})


def test_missing_chromium_skips_with_the_reason_but_fails_under_ci(monkeypatch, tmp_path):
    monkeypatch.setattr(page_helpers, "CHROMIUM", tmp_path / "no-chromium")
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match="apt-get install -y chromium chromium-driver"):
        chromium_or_skip()
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="CI must run the browser test"):
        chromium_or_skip()


@slow
def test_an_object_not_in_this_home_is_said_so_with_the_closest(site, driver, tmp_path):
    url, home = site
    # a photo of something this home does not hold: magenta and cyan stripes
    stripes = np.zeros((240, 320, 3), np.uint8)
    stripes[:, ::2] = (230, 30, 220)
    stripes[:, 1::2] = (20, 220, 230)
    path = tmp_path / "elsewhere.jpg"
    Image.fromarray(stripes).save(path, quality=90)
    open_page(driver, url)
    upload(driver, path)
    summary = driver.find_element(By.ID, "summary")
    assert summary.text.startswith("Not in this home as far as I know — closest: ")
    assert summary.get_attribute("data-found") == "false"
    assert "confidence" in driver.find_element(By.ID, "confidence").text
    assert len(shown_instances(driver)) == 3  # the closest candidates are still listed
    # a photo of one of its own objects is found, with its confidence
    table = next(iid for iid, (cat, _) in home.crops.items() if cat == "table")
    upload(driver, home.crops[table][1])
    assert driver.find_element(By.ID, "summary").get_attribute("data-found") == "true"
    assert driver.find_element(By.ID, "answer-name").text == f"table (instance {table})"

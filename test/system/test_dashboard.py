"""The web dashboard in a real headless Chromium, against a running bridge + controller."""

from __future__ import annotations

import json
import os
import re
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pytest

from bench.browser import CHROMEDRIVER, CHROMIUM, headless_chromium
from jointctl_ros.paths import SOURCE_ROOT as REPO
from jointctl_ros.ros.processes import NodeProcess, node_command, ros_env
from test.support.client import RosClient
from test.support.domains import claim_domain

# One set of processes (bridge, controller, dashboard) and one browser serve all the cases
# of this file, in file order; they run in a ROS domain of their own and are stopped when
# the module ends, also on failure. The browser resolves no name but 127.0.0.1, so the page
# provably loads from this machine only.
#
# Needs Debian's ``chromium`` and ``chromium-driver`` (``.ci/run`` installs them). Without
# them the module fails in CI (CI=true) and is skipped with the reason elsewhere.

T = TypeVar("T")
CONTROLLER = "/joint_space_controller"
URL_LINE = re.compile(r"dashboard at (http://127\.0\.0\.1:\d+/[\w-]+/)")
WINDOW = (1440, 900)
VISER_THROTTLE = 1.0  # [s] well past viser's 50 ms input throttle, also when the browser is starved

pytestmark = pytest.mark.xdist_group("dashboard")  # one browser at a time on 2 cores


def _browser_missing() -> str | None:
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not (shutil.which(p) or Path(p).is_file())]
    if missing:
        return (
            f"headless Chromium is needed and not installed ({', '.join(missing)} missing): "
            "apt-get install chromium chromium-driver"
        )
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "the selenium package is missing: make venv installs requirements-dev.txt"
    return None


def wait_until(predicate: Callable[[], T], timeout: float, what: str, poll: float = 0.2) -> T:
    """Poll ``predicate`` (a browser has no event to wait on) until truthy or timeout."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(poll)


@dataclass
class Stack:
    domain: int
    procs: list[NodeProcess]
    client: RosClient
    driver: Any
    url: str
    states: list[Any]

    def q(self) -> np.ndarray | None:
        return np.array(self.states[-1].feedback.positions) if self.states else None

    def q_d(self) -> np.ndarray | None:
        return np.array(self.states[-1].reference.positions) if self.states else None

    def logs(self) -> str:
        return "\n".join(f"----- {p.name} -----\n{p.output()[-4000:]}" for p in self.procs)


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    reason = _browser_missing()
    if reason is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"the dashboard browser test cannot run in CI: {reason}")
        pytest.skip(f"the dashboard browser test cannot run here: {reason}")
    from control_msgs.msg import JointTrajectoryControllerState

    logs = tmp_path_factory.mktemp("dashboard")
    config = REPO / "config" / "iiwa.yaml"
    previous = os.environ.get("ROS_DOMAIN_ID")
    with claim_domain() as domain:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        env = ros_env(domain)
        procs: list[NodeProcess] = []
        client: RosClient | None = None
        driver: Any = None
        try:
            for name, cmd in (
                # Real time at most: the page is meant to show the arm at real speed,
                # and an unlimited loop would take a core from the tests beside it.
                (
                    "sim_bridge",
                    node_command("sim_bridge", config, params={"max_real_time_factor": 1.0}),
                ),
                ("controller", node_command("controller", config)),
                (
                    "dashboard",
                    node_command("dashboard", params={"port": 0, "plot_window": 5.0}),
                ),
            ):
                procs.append(NodeProcess(cmd, env, name, log_dir=logs, cwd=REPO))
            client = RosClient(domain, "dashboard_test")
            states: list[Any] = []
            client.node.create_subscription(
                JointTrajectoryControllerState, f"{CONTROLLER}/controller_state", states.append, 50
            )
            dashboard = procs[2]
            url: str = wait_until(
                lambda: ((m := URL_LINE.search(dashboard.output())) and m[1]) or "",
                60.0,
                "the dashboard's URL",
            )
            client.wait_for(lambda: len(states) > 0, 60.0, "controller_state")
            driver = headless_chromium(WINDOW, logs=True)
            yield Stack(domain, procs, client, driver, url, states)
        except BaseException:
            for proc in procs:
                proc.stop()
            print("\n".join(f"----- {p.name} -----\n{p.output()[-6000:]}" for p in procs))
            raise
        finally:
            if driver is not None:
                driver.quit()
            if client is not None:
                client.close()
            for proc in reversed(procs):
                proc.stop()
            if previous is None:
                os.environ.pop("ROS_DOMAIN_ID", None)
            else:
                os.environ["ROS_DOMAIN_ID"] = previous


# ---------------------------------------------------------------------- page helpers
def xpath_literal(text: str) -> str:
    return f'"{text}"' if '"' not in text else f"'{text}'"


def find(driver: Any, xpath: str, timeout: float = 30.0) -> Any:
    from selenium.webdriver.common.by import By

    return wait_until(
        lambda: next(iter(driver.find_elements(By.XPATH, xpath)), None), timeout, xpath
    )


def click_button(driver: Any, label: str) -> None:
    button = find(driver, f"//button[normalize-space(.)={xpath_literal(label)}]")
    # A script click: the floating panels may cover the button's centre in a screenshot
    # layout, which a user would scroll away but WebDriver's pointer click refuses.
    driver.execute_script(
        "arguments[0].scrollIntoView({block: 'center'}); arguments[0].click();", button
    )


def field(driver: Any, label: str) -> Any:
    """The input next to a viser label (labels are ``<label>`` left of the input)."""
    return find(
        driver,
        f"//label[normalize-space(.)={xpath_literal(label)}]/../../following-sibling::*[1]//input[not(@type='hidden')]",
    )


def type_into(driver: Any, label: str, text: str) -> None:
    """Type into a field as a user does; checked, since a lost keystroke would make a
    later assertion fail far from its cause."""
    from selenium.webdriver.common.keys import Keys

    def attempt() -> bool:
        element = field(driver, label)
        driver.execute_script("arguments[0].scrollIntoView({block: 'center'});", element)
        element.click()
        element.send_keys(Keys.CONTROL, "a")
        element.send_keys(Keys.BACKSPACE)
        element.send_keys(text)
        return bool(field(driver, label).get_attribute("value") == text)

    wait_until(attempt, 30.0, f"{text!r} typed into {label!r}", poll=0.5)
    # viser's client sends input changes through a 50 ms throttle that keeps only the
    # latest message, and a button click goes through the same one: a click within 50 ms
    # of the last keystroke replaces the value update. The server echoes nothing to wait
    # on, so wait out the throttle window (a user's click is never that quick).
    time.sleep(VISER_THROTTLE)


def page_says(stack: Stack) -> str:
    """The page's result lines, for failure messages."""
    lines = re.findall(r"(?:last action|applied|refused).*", page_text(stack.driver))
    return " | ".join(lines) + f"\n{stack.logs()}"


def page_text(driver: Any) -> str:
    return str(driver.execute_script("return document.body.innerText"))


def screenshot(driver: Any) -> np.ndarray:
    """The viewport as an (h, w, 3) float array in [0, 1]."""
    import io

    import matplotlib.image

    png = driver.get_screenshot_as_png()
    return np.asarray(matplotlib.image.imread(io.BytesIO(png), format="png"))[..., :3]


_RECT = (
    "const r = e.getBoundingClientRect();"
    "return [r.left, r.top, r.right, r.bottom, window.devicePixelRatio];"
)


def _pixels(r: list[float]) -> tuple[int, int, int, int]:
    s = r[4]
    return round(r[0] * s), round(r[1] * s), round(r[2] * s), round(r[3] * s)


def rect(driver: Any, element: Any) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) of an element in screenshot pixels."""
    return _pixels(driver.execute_script("const e = arguments[0];" + _RECT, element))


def error_plot_rect(driver: Any) -> tuple[int, int, int, int]:
    """The tracking-error chart, found and measured in one script (uPlot re-renders as
    it updates, so an element handle kept between two calls can go stale)."""
    from selenium.common.exceptions import WebDriverException

    def measure() -> list[float]:
        try:
            return driver.execute_script(
                "const e = [...document.querySelectorAll('.uplot')].find(u =>"
                " (u.querySelector('.u-title') || {}).textContent?.includes('tracking error'));"
                "if (!e) return [];" + _RECT
            )
        except WebDriverException:
            return []

    return _pixels(wait_until(measure, 30.0, "the tracking-error chart"))


def scene_region(driver: Any) -> tuple[int, int, int, int]:
    """The 3D canvas (where the arm is drawn): both panels are docked beside it."""
    from selenium.webdriver.common.by import By

    canvases = driver.find_elements(By.TAG_NAME, "canvas")
    canvas = max(canvases, key=lambda c: c.size["width"] * c.size["height"])
    return rect(driver, canvas)


def crop(image: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    x0, y0, x1, y1 = box
    return image[y0:y1, x0:x1]


def dismiss_notifications(driver: Any) -> None:
    """Close viser's 'software WebGL' notice: it covers part of the scene."""
    driver.execute_script(
        "document.querySelectorAll('.mantine-Notification-closeButton, "
        ".mantine-Notification-root button').forEach(b => b.click());"
    )


def get_parameter(stack: Stack, name: str) -> Any:
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    reply = stack.client.call(
        GetParameters, f"{CONTROLLER}/get_parameters", GetParameters.Request(names=[name])
    )
    return parameter_value_to_python(reply.values[0])


def open_page(stack: Stack) -> None:
    if stack.driver.current_url.startswith(stack.url):
        return
    stack.driver.get(stack.url)
    wait_until(lambda: "Connected" in page_text(stack.driver), 60.0, "the page to connect")
    find(stack.driver, "//button[normalize-space(.)='go']", 60.0)  # the robot controls


# ---------------------------------------------------------------------- cases
def test_page_loads_from_this_machine_with_no_console_error(stack: Stack) -> None:
    open_page(stack)
    entries = stack.driver.get_log("browser")
    errors = [e["message"] for e in entries if e["level"] == "SEVERE"]
    assert not errors, "console errors:\n" + "\n".join(errors)
    urls = set()
    for entry in stack.driver.get_log("performance"):
        message = json.loads(entry["message"])["message"]
        if message["method"] == "Network.requestWillBeSent":
            urls.add(message["params"]["request"]["url"])
        elif message["method"] == "Network.webSocketCreated":
            urls.add(message["params"]["url"])
    remote = [
        u
        for u in urls
        if not u.startswith(("data:", "blob:", "http://127.0.0.1:", "ws://127.0.0.1:"))
    ]
    assert urls and not remote, f"requests that leave this machine: {remote}"
    text = page_text(stack.driver)
    assert "controller: running" in text, text
    assert "bridge: rtf" in text, text


def test_canvas_shows_the_arm(stack: Stack) -> None:
    open_page(stack)
    dismiss_notifications(stack.driver)
    region = crop(screenshot(stack.driver), scene_region(stack.driver))
    # A blank canvas is one colour; the arm, its shading and the grid are many.
    dark = np.mean(np.min(region, axis=2) < 0.85)
    levels = len(np.unique(np.round(region.reshape(-1, 3) * 32), axis=0))
    assert dark > 0.01 and levels > 50, f"canvas looks blank: {dark:.3%} dark, {levels} colours"


def test_no_panel_covers_the_3d_view(stack: Stack) -> None:
    # The camera frames the arm in the middle of the canvas: that middle must be visible,
    # so no panel may lie over the canvas (a floating control panel covered half of it).
    open_page(stack)
    dismiss_notifications(stack.driver)
    # A point is covered when the element there, or one around it, shows text and does
    # not enclose the whole canvas: a panel (viser's own overlays are empty or span it).
    covered = stack.driver.execute_script(
        "const area = c => { const r = c.getBoundingClientRect(); return r.width * r.height; };"
        "const c = [...document.querySelectorAll('canvas')].reduce("
        "  (a, b) => (area(a) >= area(b) ? a : b));"
        "const r = c.getBoundingClientRect(); const out = [];"
        "const encloses = a => a.left <= r.left + 1 && a.top <= r.top + 1"
        "  && a.right >= r.right - 1 && a.bottom >= r.bottom - 1;"
        "for (let i = 1; i < 10; i++) for (let j = 1; j < 10; j++) {"
        "  const x = r.left + (r.width * i) / 10, y = r.top + (r.height * j) / 10;"
        "  let over = null;"
        "  for (let a = document.elementFromPoint(x, y); a && !over; a = a.parentElement)"
        "    if (a.innerText && a.innerText.trim() && !encloses(a.getBoundingClientRect()))"
        "      over = a;"
        "  if (over)"
        "    out.push(`(${Math.round(x)}, ${Math.round(y)}): ${over.innerText.slice(0, 30)}`);"
        "}"
        "return out;"
    )
    assert not covered, "the 3D view is covered at " + "; ".join(covered)


def test_a_push_shows_in_the_error_plot(stack: Stack) -> None:
    open_page(stack)
    title = re.compile(r"peak \|e\| in the plot: ([\d.]+) mrad")

    def peak() -> float | None:
        m = title.search(page_text(stack.driver))
        return float(m[1]) if m else None

    # The arm has been at rest since the start: the plot shows the resting error.
    quiet = wait_until(lambda: (p := peak()) is not None and p + 1e-9, 30.0, "the error plot")
    plot = find(stack.driver, "//*[contains(text(), 'tracking error')]/ancestor::div[.//canvas][1]")
    box = rect(stack.driver, plot)
    before = crop(screenshot(stack.driver), box)
    seen = len(stack.states)
    click_button(stack.driver, "push")
    wait_until(lambda: "push (" in page_text(stack.driver), 10.0, "the push to be sent")

    def node_peak() -> float:  # [mrad] in the controller's own error since the click
        return 1e3 * max((np.abs(s.error.positions).max() for s in stack.states[seen:]), default=0)

    # The controller's side first (the push reached the arm), then the page's plot.
    stack.client.wait_for(lambda: node_peak() > 2.0, 60.0, "the push in the controller's error")
    pushed = wait_until(
        lambda: (p := peak()) is not None and p > max(5 * quiet, 2.0) and p,
        60.0,
        f"the push in the error plot (the controller's peak: {node_peak():.2f} mrad, "
        f"the plot's at rest: {quiet:.3f} mrad)",
    )
    after = crop(screenshot(stack.driver), error_plot_rect(stack.driver))
    changed = (
        np.mean(np.any(np.abs(after - before) > 0.1, axis=2)) if after.shape == before.shape else 1
    )
    assert changed > 0.005, f"the error plot did not change (peak {quiet} -> {pushed} mrad)"


def test_a_trajectory_sent_from_the_page_moves_the_drawn_arm(stack: Stack) -> None:
    open_page(stack)
    dismiss_notifications(stack.driver)
    box = scene_region(stack.driver)
    before = crop(screenshot(stack.driver), box)
    q0 = stack.q()
    assert q0 is not None
    target = float(np.round(q0[0] + 1.0, 2))
    type_into(stack.driver, "joint 1", f"{target}")
    type_into(stack.driver, "duration [s]", "1")
    click_button(stack.driver, "go")
    stack.client.wait_for(
        lambda: (q := stack.q()) is not None and abs(q[0] - target) < 0.01,
        60.0,
        f"joint 1 at {target} rad",
    )
    wait_until(
        lambda: (
            np.mean(np.any(np.abs(crop(screenshot(stack.driver), box) - before) > 0.1, axis=2))
            > 0.01
        ),
        20.0,
        "the drawn arm to move (1 % of the scene's pixels changed)",
        poll=0.5,
    )


def test_a_gain_changed_in_the_page_changes_the_parameter(stack: Stack) -> None:
    open_page(stack)
    type_into(stack.driver, "omega 1", "24.5")
    click_button(stack.driver, "apply inverse_dynamics gains")

    def omega() -> list[float] | None:
        value = get_parameter(stack, "inverse_dynamics.omega")
        return list(value) if not isinstance(value, float) and value[0] == 24.5 else None

    what = "inverse_dynamics.omega[0] = 24.5"
    try:
        value = wait_until(omega, 30.0, what) or []
    except AssertionError:
        last = re.findall(r"last action.*", page_text(stack.driver))
        raise AssertionError(f"no {what}; the page says {last}: {page_says(stack)}") from None
    assert list(value[1:]) == [20.0] * 6, page_says(stack)
    assert list(value[1:]) == [20.0] * 6
    wait_until(lambda: "applied" in page_text(stack.driver), 10.0, "the page to say 'applied'")


def test_an_invalid_gain_shows_the_refusal(stack: Stack) -> None:
    open_page(stack)
    type_into(stack.driver, "omega 2", "-5")
    click_button(stack.driver, "apply inverse_dynamics gains")
    try:
        text: str = wait_until(
            lambda: next((t for t in [page_text(stack.driver)] if "must be > 0" in t), ""),
            30.0,
            "the controller's refusal on the page",
        )
    except AssertionError as exc:
        raise AssertionError(f"{exc}: {page_says(stack)}") from None
    assert "refused" in text and "inverse_dynamics.omega" in text, text
    # Joint 2's ω unchanged, whether the parameter is still one scalar for every joint
    # (this test alone) or per joint (after an earlier test of the module applied gains).
    omega = get_parameter(stack, "inverse_dynamics.omega")
    assert (omega if isinstance(omega, float) else omega[1]) == 20.0
    # Not a number: refused by the page itself, nothing sent.
    type_into(stack.driver, "omega 2", "fast")
    click_button(stack.driver, "apply inverse_dynamics gains")
    wait_until(
        lambda: "'fast' is not a number" in page_text(stack.driver), 10.0, "the page's refusal"
    )
    type_into(stack.driver, "omega 2", "20")


def test_hold_reaches_the_controller(stack: Stack) -> None:
    open_page(stack)
    q0 = stack.q()
    assert q0 is not None
    type_into(stack.driver, "joint 1", f"{float(np.round(q0[0] - 1.0, 2))}")
    # Long: the click on "hold" must land before the motion ends however busy the
    # machine is.
    type_into(stack.driver, "duration [s]", "60")
    click_button(stack.driver, "go")
    stack.client.wait_for(
        lambda: (q := stack.q_d()) is not None and abs(q[0] - q0[0]) > 0.005, 120.0, "the motion"
    )
    click_button(stack.driver, "hold")
    wait_until(lambda: "hold: " in page_text(stack.driver), 30.0, "the hold reply on the page")

    def after(count: int) -> np.ndarray:
        stack.client.wait_for(lambda: len(stack.states) > count, 30.0, f"{count} states")
        q_d = stack.q_d()
        assert q_d is not None
        return q_d

    # Held: the reference stops where the motion was (states in flight before the
    # reply are let through first).
    held = after(len(stack.states) + 10)
    now = after(len(stack.states) + 20)
    assert abs(now[0] - held[0]) < 1e-9, f"the reference still moves: {held[0]} -> {now[0]}"
    assert abs(held[0] - q0[0]) < 0.9, "hold came after the motion had ended"


def test_a_second_browser_sees_the_page_and_leaving_costs_nothing(stack: Stack) -> None:
    open_page(stack)
    driver = stack.driver
    first = driver.current_window_handle
    driver.switch_to.new_window("tab")
    try:
        driver.get(stack.url)
        wait_until(lambda: "controller: running" in page_text(driver), 60.0, "the second page")
    finally:
        driver.close()  # gone mid-stream, without a goodbye
        driver.switch_to.window(first)
    t = re.compile(r"t = ([\d.]+) s")

    def shown_time() -> float:
        m = t.search(page_text(driver))
        return float(m[1]) if m else -1.0

    before = wait_until(shown_time, 30.0, "the time on the first page")
    wait_until(lambda: shown_time() > before + 0.1, 30.0, "the first page to keep updating")
    assert stack.procs[2].alive(), stack.logs()


def test_the_law_drop_down_switches_the_law_and_the_lyapunov_plot_fills(stack: Stack) -> None:
    from selenium.webdriver.common.by import By

    open_page(stack)
    select = field(stack.driver, "law")
    stack.driver.execute_script("arguments[0].scrollIntoView({block: 'center'});", select)
    select.click()
    option = find(stack.driver, "//*[@role='option'][normalize-space(.)='pd_gravity']")
    stack.driver.execute_script("arguments[0].click();", option)
    wait_until(
        lambda: get_parameter(stack, "law") == "pd_gravity", 30.0, "law = pd_gravity on the node"
    )
    wait_until(
        lambda: stack.driver.find_elements(By.XPATH, "//label[normalize-space(.)='kp 1']"),
        30.0,
        "the pd_gravity gain fields",
    )
    wait_until(lambda: "law pd_gravity" in page_text(stack.driver), 30.0, "the status line")
    energy = re.compile(r"V: ([\d.e+-]+) J \(latest\)")
    wait_until(lambda: energy.search(page_text(stack.driver)), 30.0, "V on the page")


def test_robot_side_text_is_shown_as_text(stack: Stack) -> None:
    """A rejection reason naming a joint chosen by whoever publishes: shown literally,
    never rendered as markdown or HTML (viser's markdown allows raw HTML)."""
    from selenium.webdriver.common.by import By
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    open_page(stack)
    hostile = "<img src=x onerror=window.pwned=1>**j** [l](javascript:x)"
    pub = stack.client.node.create_publisher(JointTrajectory, f"{CONTROLLER}/joint_trajectory", 10)
    names = list(stack.states[-1].joint_names)
    msg = JointTrajectory(joint_names=[*names, hostile])
    point = JointTrajectoryPoint(positions=[0.0] * (len(names) + 1))
    point.time_from_start.sec = 1
    msg.points = [point]

    def shown() -> bool:
        pub.publish(msg)  # until the controller has matched the publisher and refused it
        return hostile in page_text(stack.driver)

    try:
        wait_until(shown, 90.0, "the rejection reason on the page", poll=0.5)
    finally:
        stack.client.node.destroy_publisher(pub)
    assert stack.driver.execute_script("return window.pwned === undefined")
    assert not stack.driver.find_elements(By.XPATH, "//img[@src='x']")
    assert not stack.driver.find_elements(By.XPATH, "//a[contains(@href, 'javascript')]")

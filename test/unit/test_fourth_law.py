"""A throwaway fourth law, registered in process only: the experiments' gain selection,
the core demo and the dashboard's gain panel take it from ``LAWS`` with no other change."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
from numpy import add

from bench import law_compute
from jointctl_ros.apps import bringup, core_demo
from jointctl_ros.core import config, robot_params, robots
from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.gains import joint_vector
from jointctl_ros.core.laws import (
    LAWS,
    ControlLaw,
    check_law_class,
    make_law,
    registered,
    tracking_laws,
)
from jointctl_ros.core.reference import Reference
from jointctl_ros.dashboard.commands import CommandLimits
from jointctl_ros.dashboard.gain_panel import gain_panel, read_gains
from jointctl_ros.experiments import cli, plots
from jointctl_ros.experiments.context import ExperimentContext
from jointctl_ros.experiments.params import parse_overrides
from jointctl_ros.experiments.scenarios import gain_sets
from jointctl_ros.paths import SOURCE_ROOT
from test.support.models import iiwa

NAME = "pd_feedforward"


class PDFeedforward(ControlLaw):
    """τ = B(q) q̈_d + C(q, q̇) q̇ + g(q) + K e + D ė: PD on top of the full dynamics
    feedforward; on an exact model B ë + D ė + K e = 0."""

    name: ClassVar[str] = NAME
    order: ClassVar[int] = 50
    label: ClassVar[str] = "PD + feedforward"
    color: ClassVar[str] = "#9467bd"
    parameters: ClassVar[Mapping[str, tuple[float, str]]] = {
        "k": (100.0, "stiffness K per joint [Nm/rad], > 0"),
        "d": (10.0, "damping D per joint [Nm·s/rad], > 0"),
    }
    stiffness_gain: ClassVar[str] = "k"
    damping_gain: ClassVar[str] = "d"
    preset_rule: ClassVar[str] = "k_i = B_ii(q0)ω², d_i = 2ζωB_ii(q0)"

    @classmethod
    def preset(
        cls, B_q0: np.ndarray, omega: float, zeta: float, inertia: float = 1.0
    ) -> dict[str, Any]:
        b = np.diag(B_q0)
        return {"k": (b * omega * omega).tolist(), "d": (2.0 * zeta * omega * b).tolist()}

    def _set_gains(self, gains: Mapping[str, Any]) -> None:
        self.k = joint_vector(self._param("k"), gains["k"], self.n)
        self.d = joint_vector(self._param("d"), gains["d"], self.n)
        self._gain_rows = np.concatenate([self.k, self.d])

    def gains(self) -> dict[str, np.ndarray]:
        return {"k": self.k, "d": self.d}

    def _torque(self, q: np.ndarray, dq: np.ndarray, ref: Reference, out: np.ndarray) -> np.ndarray:
        self._rnea(q, dq, ref.ddq, out)
        add(out, self._e, out)
        add(out, self._de, out)
        return out


@pytest.fixture
def fourth(monkeypatch: pytest.MonkeyPatch) -> Iterator[type[ControlLaw]]:
    with registered(PDFeedforward):
        # What importing config does for a shipped law: its gains join the node's table.
        monkeypatch.setattr(config, "PARAMETERS", {**config.PARAMETERS, **config._gain_specs()})
        yield PDFeedforward
    assert NAME not in LAWS


def test_the_law_is_registered_for_the_block_only() -> None:
    before = dict(LAWS)
    with registered(PDFeedforward):
        assert list(LAWS)[-1] == NAME
        law = make_law(NAME, iiwa())
        assert law.gains()["k"].tolist() == [100.0] * 7
        with pytest.raises(ValueError, match="registered already"), registered(PDFeedforward):
            pass
    assert before == LAWS
    with pytest.raises(ConfigError, match=r"law: must be one of .*got 'pd_feedforward'"):
        make_law(NAME, iiwa())


def test_the_experiments_choose_its_gains_from_its_preset(
    fourth: type[ControlLaw], tmp_path: Path
) -> None:
    model, q0 = iiwa(), core_demo.home()
    gains = gain_sets.comparable(model, q0)
    assert list(gains) == list(tracking_laws())  # hand guiding has no (ω, ζ) to match
    assert NAME in gains
    b = np.diag(model.B(q0))
    np.testing.assert_allclose(gains[NAME]["k"], b * gain_sets.OMEGA**2)
    # The (ω, ζ) its gains give, read back through the law's own error rates.
    omega, zeta = gain_sets.omega_zeta(model, q0, NAME, gains[NAME])
    assert omega == pytest.approx(gain_sets.OMEGA) and zeta == pytest.approx(gain_sets.ZETA)
    assert "PD + feedforward: k_i = B_ii(q0)ω²" in gain_sets.note(gain_sets.OMEGA, None)

    # Overriding another law's gains: the fourth follows its (ω, ζ), as every law does.
    ctx = ExperimentContext(
        tmp_path,
        overrides=parse_overrides(["inverse_dynamics.omega=15"]),
        laws=tuple(LAWS),
        domain_id=0,
        stream=None,
    )
    chosen, omega, zeta = gain_sets.following(ctx, q0)
    assert (omega, zeta) == pytest.approx((15.0, gain_sets.ZETA))
    for law in tracking_laws():
        assert gain_sets.omega_zeta(ctx.model, q0, law, chosen[law]) == pytest.approx((15.0, 1.0))
    # Its own gains overridden: they are kept, and set (ω, ζ) for the others.
    ctx.overrides = parse_overrides([f"{NAME}.d=[{', '.join(str(4 * x) for x in b)}]"])
    chosen, omega, zeta = gain_sets.following(ctx, q0)
    np.testing.assert_allclose(chosen[NAME]["d"], 4 * b)
    assert (omega, zeta) == pytest.approx((gain_sets.OMEGA, 0.2))
    assert chosen["inverse_dynamics"] == {"omega": pytest.approx(10.0), "zeta": pytest.approx(0.2)}
    assert plots.law_style(NAME) == ("PD + feedforward", "#9467bd")


def test_the_core_demo_runs_it_on_its_preset(
    fourth: type[ControlLaw], capsys: pytest.CaptureFixture[str]
) -> None:
    model = iiwa()
    np.testing.assert_array_equal(core_demo.home(), robots.robot(core_demo.ROBOT).home)
    gains = core_demo.demo_gains(model, NAME)
    np.testing.assert_allclose(gains["k"], np.diag(model.B(core_demo.home())) * 20.0**2)
    # The full feedforward tracks the sinusoid as inverse dynamics does, PD + g lags.
    ours = core_demo.run_case(model, NAME, "tracking", 0.5, 1e-3)
    pd = core_demo.run_case(model, "pd_gravity", "tracking", 0.5, 1e-3)
    assert ours["max"] < 1e-6 < pd["max"]
    assert core_demo.main(["--duration", "0.02"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[:2] for line in lines if NAME in line] == [
        ["regulation", NAME],
        ["tracking", NAME],
    ]
    assert f"{2 * len(tracking_laws())} cases" in lines[-1]


def test_a_record_without_params_file_gets_its_gains_from_the_preset(
    fourth: type[ControlLaw],
) -> None:
    record = robots.robot("panda")  # its params file is not read: the record's gains
    _bridge, params = robot_params.node_params(record)
    B = robot_params.record_model(record).B(np.array(record.home))
    b = np.diag(B)
    np.testing.assert_allclose(params[f"{NAME}.k"], b * robot_params.OMEGA**2)
    np.testing.assert_allclose(
        params[f"{NAME}.d"], 2.0 * robot_params.ZETA * robot_params.OMEGA * b
    )
    for law, cls in LAWS.items():  # every law's preset there, and the controller takes it
        preset = cls.preset(B, robot_params.OMEGA, robot_params.ZETA, robot_params.INERTIA)
        for gain, value in preset.items():
            np.testing.assert_array_equal(params[f"{law}.{gain}"], value)
        cfg, _model = config.load({**params, "law": law})
        assert cfg.law == law


def test_the_dashboard_builds_its_gain_folder(fourth: type[ControlLaw]) -> None:
    folders = {folder.law: folder for folder in gain_panel(["1", "2", "3"])}
    assert list(folders) == list(LAWS)
    folder = folders[NAME]
    assert (folder.title, folder.color, folder.button) == (
        "PD + feedforward gains",
        (0x94, 0x67, 0xBD),
        f"apply {NAME} gains",
    )
    assert [row.parameter for row in folder.rows] == [f"{NAME}.k", f"{NAME}.d"]
    assert folder.rows[0].fields == ("k 1", "k 2", "k 3")
    assert folder.rows[0].text == "`k`: stiffness K per joint [Nm/rad], > 0"
    joints = ("j1", "j2", "j3")
    texts = {f"{NAME}.k": ["1", "2", "3"], f"{NAME}.d": ["0.5", " 1 ", "2e1"]}
    gains = read_gains(folder, texts, joints)
    assert gains == {f"{NAME}.k": [1.0, 2.0, 3.0], f"{NAME}.d": [0.5, 1.0, 20.0]}
    with pytest.raises(ValueError, match=r"pd_feedforward\.d of joint 'j2': 'x' is not a number"):
        read_gains(folder, {**texts, f"{NAME}.d": ["1", "x", "1"]}, joints)
    # The node's own check of what the page sends knows the law's gains too.
    limits = CommandLimits(joints, (0.0,) * 3, (1.0,) * 3, ("link",), 1.0, 10.0, 100.0, 1.0)
    assert limits.gains(gains) == gains


def test_the_controller_declares_and_checks_its_gains(
    fourth: type[ControlLaw], monkeypatch: pytest.MonkeyPatch
) -> None:
    # The node declares config.PARAMETERS, whose `<law>.<gain>` entries _gain_specs builds
    # from LAWS when config is imported: a shipped law is in it with no change to
    # config.py. This law came later, so the table is rebuilt here the same way.
    specs = config._gain_specs()
    assert specs[f"{NAME}.k"].default == 100.0
    assert specs[f"{NAME}.k"].description.startswith("stiffness K per joint [Nm/rad], > 0;")
    monkeypatch.setattr(config, "PARAMETERS", {**config.PARAMETERS, **specs})
    # Its defaults are uniform, like PD's: the stability check refuses them on the wrist.
    with pytest.raises(ConfigError, match=r"pd_feedforward\.d: makes the error of joint"):
        config.load({"law": NAME})
    preset = PDFeedforward.preset(iiwa().B(core_demo.home()), 20.0, 1.0)
    cfg, _model = config.load({"law": NAME, **{f"{NAME}.{g}": v for g, v in preset.items()}})
    assert cfg.law == NAME
    np.testing.assert_allclose(cfg.gains[NAME]["k"], preset["k"])


def test_the_law_cost_benchmark_times_it_without_a_seed_form(fourth: type[ControlLaw]) -> None:
    result = law_compute.measure_subject("iiwa", rounds=2, laws=tuple(LAWS), repeat=1)
    assert set(result["ratio_vs_rnea"]) == set(LAWS)
    assert set(result["speedup_vs_seed"]) == set(LAWS) - {NAME, "hand_guiding"}


def test_the_command_lines_offer_it(fourth: type[ControlLaw]) -> None:
    assert bringup.parse_args(["--law", NAME]).law == NAME
    assert cli.parser().parse_args(["tracking", "--law", NAME]).law == [NAME]


LAW_MODULE = """
from typing import ClassVar

from jointctl_ros.core.laws.impedance import Impedance


class Stiff(Impedance):
    name: ClassVar[str] = "stiff_impedance"
    order: ClassVar[int] = 15
    label: ClassVar[str] = "stiff impedance"
    color: ClassVar[str] = "#8c564b"
"""


def test_a_law_is_one_new_module_of_the_package(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The shipped package's modules plus one file in a second folder of the same package
    # path: discover() finds its law, placed by its order, with no other file changed.
    from jointctl_ros.core import laws

    extra = tmp_path / "more_laws"
    extra.mkdir()
    (extra / "stiff.py").write_text(LAW_MODULE)
    monkeypatch.setattr(laws, "__path__", [*laws.__path__, str(extra)])
    found = laws.discover(laws.__name__, laws.__path__)
    assert list(found) == [
        "pd_gravity",
        "stiff_impedance",
        "inverse_dynamics",
        "impedance",
        "hand_guiding",
    ]
    assert found["stiff_impedance"].preset(np.eye(7), 10.0, 1.0)["stiffness"] == 100.0
    # A second module using a shipped law's name is refused, naming both modules.
    (extra / "clash.py").write_text(LAW_MODULE.replace("stiff_impedance", "impedance"))
    with pytest.raises(
        TypeError, match=r"law name 'impedance' is used by .*clash and .*laws.impedance"
    ):
        laws.discover(laws.__name__, laws.__path__)
    # One that declares too little is refused by name.
    (extra / "clash.py").unlink()
    (extra / "unordered.py").write_text(LAW_MODULE.replace("= 15", '= "first"  # type: ignore'))
    with pytest.raises(TypeError, match=r"Stiff\.order = 'first': must be an integer"):
        laws.discover(laws.__name__, laws.__path__)


def test_contributings_steps_name_what_the_registry_checks() -> None:
    """ "Adding a control law" names every attribute the registry refuses a law without,
    every method a law implements, the base class of an acceleration law and the command
    that writes the gains' docs rows."""
    text = (SOURCE_ROOT / "CONTRIBUTING.md").read_text()
    section = text.split("## Adding a control law", 1)[1].split("\n## ", 1)[0]
    declared = ("name", "order", "label", "color", "parameters", "stiffness_gain", "damping_gain")
    for attribute in (*declared, "preset_rule"):
        broken = type("Broken", (PDFeedforward,), {attribute: None})
        with pytest.raises(TypeError, match=attribute):
            check_law_class(broken)
        assert f"`{attribute}`" in section, attribute
    for method in sorted(ControlLaw.__abstractmethods__):
        assert f"`{method}(" in section, method
    assert "`AccelerationLaw`" in section and "`make params-docs`" in section

"""Load the MuJoCo gimbal with a Dynamixel servo model on each joint.

Usage::

    from sim.model import load_gimbal
    g = load_gimbal(("XL430-W250", "XM430-W350", "XL430-W250"))
    mujoco.mj_step(g.model, g.data, nstep=20)

``models/gimbal.xml`` is the mechanics (rings, payload, sensors, cameras);
``models/servos.toml`` holds the servo data with a source per value. ``load_gimbal`` edits the MJCF
through ``mujoco.MjSpec`` *before* compiling, so derived quantities (body masses and inertias from
the servo case mass, the actuator's motor constants) are computed by MuJoCo's compiler, never
patched into ``MjModel``.

The servo model, per joint (all in output-shaft units, radians, N·m):

- **Motor**: MuJoCo's ``dcmotor`` actuator with ``nominal = (V_nom, stall torque, no-load speed)``,
  so K = V_nom / ω₀ and R = K V_nom / τ_stall give exactly the datasheet's straight torque–speed
  line: τ = (K/R)(v − K ω). Back-EMF caps the speed at ω₀ V/V_nom and the torque at stall.
- **Firmware position loop** (Position Control Mode, no profile): PWM duty
  d = [KPP/128 · e_ticks − KPD/16 · Δe_ticks] / 885, clipped to PWM Limit / 885, applied as
  terminal voltage v = d · V_supply (e-Manual X-series control table). It runs inside MuJoCo as the
  dcmotor's on-board controller (``input="pos"``): MuJoCo's controller commands a torque τ_c and
  drives v = (R/K) τ_c + K l̇ (back-EMF compensation). Choosing kp = (K/R) V_s · duty/rad and
  kd = K²/R + (K/R) V_s · duty/(rad/s) cancels that compensation, leaving v = V_s (P e − D ω) —
  the voltage-mode servo — clamped at Vmax = V_s · PWM Limit / 885. No Python runs per physics step.
- **Gearbox** on the joint: armature = rotor inertia · N² (reflected), viscous ``damping`` and
  Coulomb ``frictionloss``. These stay when torque is off; the motor terminals are then open
  (the H-bridge is off), so there is no back-EMF braking either.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import mujoco

from controller.dynamixel import control_table
from controller.errors import ConfigError

__all__ = [
    "ACTUATORS",
    "GIMBAL_XML",
    "JOINTS",
    "MODELS_DIR",
    "MODEL_AXES",
    "PHYSICS_STEP",
    "SERVOS_TOML",
    "SERVO_CASES",
    "SERVO_GROUP",
    "Firmware",
    "GimbalModel",
    "ServoModel",
    "check_config",
    "load_gimbal",
    "load_servo_models",
    "servo_model",
]

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
GIMBAL_XML = MODELS_DIR / "gimbal.xml"
SERVOS_TOML = MODELS_DIR / "servos.toml"
#: The model's physics timestep [s] (models/gimbal.xml: 2 kHz); control periods are multiples.
PHYSICS_STEP = 0.0005

#: Names in gimbal.xml, outer to inner.
JOINTS = ("joint1", "joint2", "joint3")
ACTUATORS = ("servo1", "servo2", "servo3")
SERVO_CASES = ("servo1_case", "servo2_case", "servo3_case")
#: Actuator group of the servos; torque off = this group disabled (``opt.disableactuator``).
SERVO_GROUP = 1


@dataclass(frozen=True, slots=True)
class Firmware:
    """X-series firmware constants shared by every model (see servos.toml for sources)."""

    ticks_per_rev: int
    pwm_full_scale: int
    p_gain_divisor: float
    d_gain_divisor: float
    d_gain_time_base_s: float

    @property
    def tick(self) -> float:
        """One encoder tick [rad]."""
        return 2 * math.pi / self.ticks_per_rev


@dataclass(frozen=True, slots=True)
class ServoModel:
    """One Dynamixel model's datasheet and firmware values, SI units (speeds in rad/s)."""

    name: str
    nominal_voltage_v: float
    stall_torque_nm: float
    no_load_speed_rad_s: float  # [rad/s] at nominal_voltage_v
    gear_ratio: float
    mass_kg: float
    position_p_gain: int
    position_d_gain: int
    pwm_limit: int
    rotor_inertia_kgm2: float
    coulomb_friction_nm: float
    viscous_friction_nms: float
    firmware: Firmware
    sources: Mapping[str, str]

    @property
    def armature(self) -> float:
        """Rotor inertia reflected through the gearbox, J N² [kg m²]."""
        return self.rotor_inertia_kgm2 * self.gear_ratio**2

    @property
    def motor_constant(self) -> float:
        """Output-side K = V_nom / ω₀ [N m/A = V s/rad]."""
        return self.nominal_voltage_v / self.no_load_speed_rad_s

    @property
    def resistance(self) -> float:
        """Output-side terminal resistance R = K V_nom / τ_stall [Ω]."""
        return self.motor_constant * self.nominal_voltage_v / self.stall_torque_nm

    def duty_per_rad(self) -> float:
        """Firmware P term: PWM duty (1 = 100 %) per radian of position error."""
        fw = self.firmware
        return (self.position_p_gain / fw.p_gain_divisor) / fw.tick / fw.pwm_full_scale

    def duty_per_rad_s(self) -> float:
        """Firmware D term: PWM duty per rad/s of error rate (time base is an estimate)."""
        fw = self.firmware
        per_tick_per_step = self.position_d_gain / fw.d_gain_divisor / fw.pwm_full_scale
        return per_tick_per_step * fw.d_gain_time_base_s / fw.tick

    def stiffness(self, supply_voltage: float) -> float:
        """Static position stiffness of the servo loop below saturation [N m/rad]."""
        return self.motor_constant / self.resistance * supply_voltage * self.duty_per_rad()

    def max_voltage(self, supply_voltage: float) -> float:
        """Largest terminal voltage the firmware applies, V_s · PWM Limit / 885 [V]."""
        return supply_voltage * self.pwm_limit / self.firmware.pwm_full_scale

    def top_speed(self, supply_voltage: float) -> float:
        """No-load speed at ``supply_voltage`` and the PWM limit [rad/s]."""
        return self.max_voltage(supply_voltage) / self.motor_constant

    def controller(self, supply_voltage: float) -> list[float]:
        """MuJoCo dcmotor ``controller`` = (kp, ki, kd, slewmax, Imax, Vmax), torque space."""
        k_over_r = self.motor_constant / self.resistance
        kp = k_over_r * supply_voltage * self.duty_per_rad()
        # K²/R cancels MuJoCo's back-EMF compensation (the firmware has none); the rest is D.
        kd = self.motor_constant * k_over_r + k_over_r * supply_voltage * self.duty_per_rad_s()
        return [kp, 0.0, kd, 0.0, 0.0, self.max_voltage(supply_voltage)]


@dataclass(frozen=True, slots=True)
class GimbalModel:
    """A compiled gimbal: MuJoCo model and data plus the servo model on each joint."""

    model: mujoco.MjModel
    data: mujoco.MjData
    servos: tuple[ServoModel, ServoModel, ServoModel]
    supply_voltage: float


#: ServoModel fields taken from controller/dynamixel/control_table.py rather than servos.toml.
_FROM_CONTROL_TABLE = (
    "nominal_voltage_v",
    "stall_torque_nm",
    "no_load_speed_rad_s",
    "position_p_gain",
    "position_d_gain",
    "pwm_limit",
)
_SERVO_KEYS = (
    "gear_ratio",
    "mass_kg",
    "rotor_inertia_kgm2",
    "coulomb_friction_nm",
    "viscous_friction_nms",
)


def _checked(table: Mapping[str, object], keys: Sequence[str], where: str) -> dict[str, float]:
    """Values of ``table`` with exactly ``keys``, each a finite number >= 0 with a source line."""
    source = table.get("source")
    if not isinstance(source, dict):
        raise ConfigError(f"{where}: expected a [{where}.source] table with a source per value")
    values = {k: v for k, v in table.items() if k != "source"}
    for name, have in (("values", set(values)), ("sources", set(source))):
        unknown, missing = have - set(keys), set(keys) - have
        if unknown or missing:
            raise ConfigError(
                f"{where}: {name} must name exactly {sorted(keys)}; unknown {sorted(unknown)}, "
                f"missing {sorted(missing)}"
            )
    for k, v in values.items():
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
            raise ConfigError(f"{where}.{k}: expected a finite number >= 0, got {v!r}")
    return {k: float(v) for k, v in values.items()}


def load_servo_models(path: Path = SERVOS_TOML) -> dict[str, ServoModel]:
    """All servo models in ``path`` by name; ``ConfigError`` naming file and key if malformed."""
    try:
        with path.open("rb") as f:
            doc = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ConfigError(f"{path}: cannot read servo models: {e}") from e
    if "firmware" not in doc:
        raise ConfigError(f"{path}: expected a [firmware] table")
    fw_vals = _checked(doc["firmware"], ("d_gain_time_base_s",), f"{path}: firmware")
    # The register-level firmware facts live in the control table; only the estimate is here.
    fw = Firmware(
        ticks_per_rev=control_table.TICKS_PER_REV,
        pwm_full_scale=control_table.PWM_FULL_SCALE,
        p_gain_divisor=control_table.POSITION_P_GAIN_DIVISOR,
        d_gain_divisor=control_table.POSITION_D_GAIN_DIVISOR,
        d_gain_time_base_s=fw_vals["d_gain_time_base_s"],
    )
    out = {}
    for name, table in doc.items():
        if name == "firmware":
            continue
        v = _checked(table, _SERVO_KEYS, f"{path}: {name}")
        if v["gear_ratio"] <= 0:
            raise ConfigError(f"{path}: {name}.gear_ratio: expected > 0, got {v['gear_ratio']!r}")
        if name not in control_table.MODELS:
            raise ConfigError(
                f"{path}: [{name}]: expected one of the models of controller/dynamixel/"
                f"control_table.py ({', '.join(sorted(control_table.MODELS))}), which holds its "
                "datasheet figures"
            )
        # Datasheet figures and factory gains: one home, the control table (e-Manual cited).
        spec = control_table.model(name)
        sources = dict(table["source"])
        table_source = f"controller/dynamixel/control_table.py, {name} (e-Manual: {spec.url})"
        for key in _FROM_CONTROL_TABLE:
            sources[key] = table_source
        out[name] = ServoModel(
            name=name,
            nominal_voltage_v=spec.nominal_voltage_v,
            stall_torque_nm=spec.stall_torque_nm,
            no_load_speed_rad_s=spec.no_load_speed_rad_s,
            gear_ratio=v["gear_ratio"],
            mass_kg=v["mass_kg"],
            position_p_gain=int(spec.defaults["Position_P_Gain"]),
            position_d_gain=int(spec.defaults["Position_D_Gain"]),
            pwm_limit=int(spec.defaults["PWM_Limit"]),
            rotor_inertia_kgm2=v["rotor_inertia_kgm2"],
            coulomb_friction_nm=v["coulomb_friction_nm"],
            viscous_friction_nms=v["viscous_friction_nms"],
            firmware=fw,
            sources=MappingProxyType(sources),
        )
    return out


def servo_model(name: str, path: Path = SERVOS_TOML) -> ServoModel:
    """One servo model by name; ``ConfigError`` listing the valid names if unknown."""
    models = load_servo_models(path)
    if name not in models:
        valid = ", ".join(sorted(models))
        raise ConfigError(f"unknown servo model {name!r}; valid models in {path.name}: {valid}")
    return models[name]


def load_gimbal(
    servo_models: Sequence[str] = ("XL430-W250",) * 3,
    *,
    supply_voltage: float = 12.0,
    coulomb_friction: bool = True,
    xml_path: Path = GIMBAL_XML,
    servos_path: Path = SERVOS_TOML,
) -> GimbalModel:
    """Compile the gimbal MJCF with a servo model per joint (outer, middle, inner).

    Parameters
    ----------
    servo_models : 3 names from ``models/servos.toml``
        E.g. ``("XL430-W250", "XM430-W350", "XL430-W250")``.
    supply_voltage : float
        Bus voltage [V]; top speed and torque scale with it (12 V is the datasheets' column).
    coulomb_friction : bool
        Keep the gearbox's Coulomb friction (``frictionloss``). ``False`` gives an idealised
        gearbox whose P-only loop has no friction dead band (see the report in the tests).

    Returns
    -------
    GimbalModel
        ``model``, ``data`` (at ``mj_forward`` of the zero pose), the servo models and voltage.
    """
    names = tuple(servo_models)
    if len(names) != 3:
        raise ConfigError(f"servo_models: expected 3 names (outer, middle, inner), got {names!r}")
    if not (isinstance(supply_voltage, int | float) and 0 < supply_voltage <= 16):
        raise ConfigError(f"supply_voltage: expected 0 < V <= 16 V, got {supply_voltage!r}")
    models = load_servo_models(servos_path)
    unknown = [n for n in names if n not in models]
    if unknown:
        raise ConfigError(
            f"unknown servo model {unknown[0]!r}; valid models in {servos_path.name}: "
            f"{', '.join(sorted(models))}"
        )
    servos = tuple(models[n] for n in names)

    spec = mujoco.MjSpec.from_file(str(xml_path))
    for joint_name, act_name, case_name, servo in zip(
        JOINTS, ACTUATORS, SERVO_CASES, servos, strict=True
    ):
        joint = spec.joint(joint_name)
        joint.armature = servo.armature
        joint.damping[0] = servo.viscous_friction_nms
        joint.frictionloss = servo.coulomb_friction_nm if coulomb_friction else 0.0
        act = spec.actuator(act_name)
        act.set_to_dcmotor(
            motorconst=[0.0, 0.0],
            resistance=0.0,
            nominal=[servo.nominal_voltage_v, servo.stall_torque_nm, servo.no_load_speed_rad_s],
            controller=servo.controller(supply_voltage),
            ctrlspec=int(mujoco.mjtCtrlInput.mjINPUT_POS),
        )
        act.group = SERVO_GROUP
        spec.geom(case_name).mass = servo.mass_kg
    # The counterweight balances servo 3's case about joint 2 (same mass, mirrored position).
    spec.geom("counterweight").mass = servos[2].mass_kg
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return GimbalModel(model=model, data=data, servos=servos, supply_voltage=float(supply_voltage))


#: The joint axes of models/gimbal.xml, outer to inner, in the zero pose.
MODEL_AXES = ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0))


def check_config(cfg: object) -> None:
    """Refuse a gimbal config the model cannot stand in for: other joint axes (the model is the
    z-y-x gimbal of models/gimbal.xml; IK with other axes would drive it wrongly) or a servo
    model without parameters in servos.toml. ``cfg`` is a ``controller.config.GimbalConfig``."""
    known = load_servo_models()
    for n, joint in enumerate(cfg.joints, start=1):  # type: ignore[attr-defined]
        where = f"{cfg.source}: [[joint]] {n}"  # type: ignore[attr-defined]
        if max(abs(a - b) for a, b in zip(joint.axis, MODEL_AXES[n - 1], strict=True)) > 1e-9:
            raise ConfigError(
                f"{where}: key 'axis': the sim models the z-y-x gimbal of models/gimbal.xml, "
                f"expected {list(MODEL_AXES[n - 1])}, got {list(joint.axis)}; use this config "
                "on hardware only, or model that gimbal"
            )
        if joint.servo not in known:
            raise ConfigError(
                f"{where}: key 'servo': the sim has parameters for {', '.join(sorted(known))} "
                f"(models/servos.toml), got {joint.servo!r}"
            )

//! `nop.Robot`: a model plus the dynamics, single or batched.

use std::sync::Arc;

use nop_core::{Data, Model};
use numpy::PyArray1;
use pyo3::prelude::*;
use rayon::prelude::*;

use crate::arrays::{read_rows, same_rows, to_numpy, Rows};
use crate::errors::IntoPyResult;

/// Rows per block between two Ctrl-C checks in a batch.
const BLOCK_ROWS: usize = 1 << 15;

/// A robot model (immutable) with its dynamics.
#[pyclass(name = "Robot", module = "nop._core", frozen)]
pub struct PyRobot {
    pub model: Arc<Model>,
}

/// Run `f(model, data, row, out_row)` for every row, in parallel, GIL released;
/// a row whose result is not finite (finite inputs too large) is an `InputError`.
fn for_each_row<F>(py: Python<'_>, model: &Arc<Model>, what: &str, rows: usize, out_width: usize, f: F) -> PyResult<Vec<f64>>
where
    F: Fn(&Model, &mut Data, usize, &mut [f64]) -> nop_core::Result<()> + Sync + Send,
{
    let f = |m: &Model, d: &mut Data, r: usize, out: &mut [f64]| -> nop_core::Result<()> {
        f(m, d, r, out)?;
        match out.iter().position(|x| !x.is_finite()) {
            None => Ok(()),
            Some(i) => Err(nop_core::NopError::Input {
                what: format!("{what}, row {r}"),
                message: format!("result component {i} is {}: the inputs are finite but too large for the result to be finite", out[i]),
            }),
        }
    };
    let mut out = vec![0.0; rows * out_width];
    if out_width == 0 {
        return Ok(out); // a robot without movable joints
    }
    if rows == 1 {
        let mut data = Data::new(model);
        f(model, &mut data, 0, &mut out).py(py)?;
        return Ok(out);
    }
    for (block, chunk) in out.chunks_mut(BLOCK_ROWS * out_width).enumerate() {
        let first = block * BLOCK_ROWS;
        py.detach(|| {
            chunk
                .par_chunks_mut(out_width)
                .enumerate()
                .with_min_len(64)
                .try_for_each_init(|| Data::new(model), |data, (k, row)| f(model, data, first + k, row))
        })
        .py(py)?;
        py.check_signals()?;
    }
    Ok(out)
}

/// One `UserWarning` per message, pointing at the caller.
fn warn_all(py: Python<'_>, prefix: &str, messages: &[String]) -> PyResult<()> {
    let category = py.get_type::<pyo3::exceptions::PyUserWarning>();
    for m in messages {
        let text = std::ffi::CString::new(format!("{prefix}{m}").replace('\0', " ")).expect("NULs replaced");
        PyErr::warn(py, &category, &text, 1)?;
    }
    Ok(())
}

impl PyRobot {
    fn rows(&self, py: Python<'_>, obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Rows> {
        read_rows(py, obj, what, self.model.nv())
    }

    fn shape(&self, rows: usize, batched: bool, matrix: bool) -> Vec<usize> {
        let n = self.model.nv();
        match (batched, matrix) {
            (false, false) => vec![n],
            (false, true) => vec![n, n],
            (true, false) => vec![rows, n],
            (true, true) => vec![rows, n, n],
        }
    }
}

/// One value per body from a number (all), a sequence of nv numbers, or a
/// mapping by name (`kind` "link" or "joint"; the others keep `base`).
fn per_body(py: Python<'_>, obj: &Bound<'_, PyAny>, what: &str, names: &[String], kind: &str, base: Vec<f64>) -> PyResult<Vec<f64>> {
    use pyo3::types::PyMapping;
    let n = names.len();
    if let Ok(x) = obj.extract::<f64>() {
        return Ok(vec![x; n]);
    }
    if let Ok(map) = obj.cast::<PyMapping>() {
        let mut out = base;
        for item in map.items()?.iter() {
            let (key, value): (Bound<'_, PyAny>, Bound<'_, PyAny>) = item.extract()?;
            let name: String = key.extract().map_err(|_| {
                crate::errors::config_error(
                    py,
                    what,
                    key.repr().map(|r| r.to_string()).unwrap_or_default(),
                    &format!("{kind} names as keys"),
                )
            })?;
            let Some(j) = names.iter().position(|x| *x == name) else {
                return Err(crate::errors::config_error(
                    py,
                    what,
                    format!("{{{name:?}: ...}}"),
                    &format!("a {kind} of the robot as key: one of {names:?}"),
                ));
            };
            out[j] = value.extract::<f64>().map_err(|_| {
                crate::errors::config_error(
                    py,
                    what,
                    format!("{{{name:?}: {}}}", value.repr().map(|r| r.to_string()).unwrap_or_default()),
                    "a number per name",
                )
            })?;
        }
        return Ok(out);
    }
    if obj.is_instance_of::<pyo3::types::PyString>() {
        return Err(crate::errors::config_error(
            py,
            what,
            format!("{:?}", obj.to_string()),
            &format!("a number, {n} numbers or a mapping by {kind} name"),
        ));
    }
    let rows = read_rows(py, obj, what, n)?;
    if rows.batched {
        return Err(crate::errors::shape_error(py, what, format!("({n},)"), format!("({}, {n})", rows.rows)));
    }
    Ok(rows.values)
}

#[pymethods]
impl PyRobot {
    /// The bundled UFactory xArm6 (6 revolute joints).
    #[staticmethod]
    fn xarm6() -> Self {
        PyRobot { model: Arc::new(nop_core::robot::bundled::xarm6()) }
    }

    /// Load a URDF file (revolute, continuous, prismatic and fixed joints).
    /// What the reader ignored (malformed visuals, collisions, materials) is
    /// a `UserWarning` each, and stays in `warnings`.
    ///
    /// A `<mimic>` joint is no coordinate: its position is multiplier ·
    /// q_master + offset, as Pinocchio's `buildModelFromUrdf(path, mimic=True)`
    /// (`mimic_joints`). A mimic of a missing, fixed or mimic joint, or a
    /// multiplier of 0, is a `UrdfError` naming the joint.
    ///
    /// `locked_joints` {name: value} holds joints fixed at a value (rad or m),
    /// as Pinocchio's `buildReducedModel`: each is no coordinate, its child
    /// links merged into the parent body. An unknown or fixed joint, or a value
    /// outside the joint's limits, is a `ConfigError` naming the joint.
    #[staticmethod]
    #[pyo3(signature = (path, locked_joints=None))]
    fn from_urdf(py: Python<'_>, path: crate::args::PathArg, locked_joints: Option<crate::args::LockedJoints>) -> PyResult<Self> {
        let path = path.0;
        let locked: Vec<(String, f64)> = locked_joints.map(|l| l.0).unwrap_or_default();
        let model = Model::from_urdf_file_locked(&path, &locked).py(py)?;
        warn_all(py, &format!("{}: ", path.display()), &model.warnings)?;
        Ok(PyRobot { model: Arc::new(model) })
    }

    /// Load a URDF description from a string (`locked_joints` as `from_urdf`).
    #[staticmethod]
    #[pyo3(signature = (text, locked_joints=None))]
    fn from_urdf_string(py: Python<'_>, text: &str, locked_joints: Option<crate::args::LockedJoints>) -> PyResult<Self> {
        let locked: Vec<(String, f64)> = locked_joints.map(|l| l.0).unwrap_or_default();
        let model = Model::from_urdf_str_locked(text, &locked).py(py)?;
        warn_all(py, "", &model.warnings)?;
        Ok(PyRobot { model: Arc::new(model) })
    }

    /// The joints held fixed at a value (`from_urdf(locked_joints=)`), {name: value}; empty when none.
    #[getter]
    fn locked_joints(&self) -> std::collections::BTreeMap<String, f64> {
        self.model.locked_joints.iter().cloned().collect()
    }

    /// The mimic joints, {name: {"joint": master, "multiplier": m, "offset": o}}
    /// (position m · q[master] + o), in body order; empty when none.
    #[getter]
    fn mimic_joints<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let out = pyo3::types::PyDict::new(py);
        for m in &self.model.mimic_joints {
            let relation = pyo3::types::PyDict::new(py);
            relation.set_item("joint", &m.joint)?;
            relation.set_item("multiplier", m.multiplier)?;
            relation.set_item("offset", m.offset)?;
            out.set_item(&m.name, relation)?;
        }
        Ok(out)
    }

    /// What the reader ignored or kept with a caveat, one sentence each naming
    /// the link or material (malformed appearance; inertias that break the
    /// triangle inequality, with the margin A + B − C).
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.model.warnings.clone()
    }

    /// Where the description came from: the URDF's absolute path, `<string>` or `bundled:xarm6`.
    #[getter]
    fn source(&self) -> String {
        self.model.source.clone()
    }

    /// This robot as text (every field, exactly; `Model::to_wire`), for
    /// `Robot.from_wire` in another process. Pickling a Robot sends it.
    fn to_wire(&self) -> String {
        self.model.to_wire()
    }

    /// The robot of a `to_wire` text, bit for bit; a text whose rebuilt
    /// `dynamics_hash` differs from the one sent is a `ConfigError`.
    #[staticmethod]
    fn from_wire(py: Python<'_>, text: &str) -> PyResult<Self> {
        Ok(PyRobot { model: Arc::new(Model::from_wire(text).py(py)?) })
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        Ok((py.get_type::<PyRobot>().getattr("from_wire")?, (self.model.to_wire(),)))
    }

    /// sha256 of the dynamics parameters (`Model::dynamics_hash`): model cards record it.
    #[getter]
    fn dynamics_hash(&self) -> String {
        self.model.dynamics_hash()
    }

    /// Robot name from the description.
    #[getter]
    fn name(&self) -> String {
        self.model.name.clone()
    }

    /// Number of position coordinates.
    #[getter]
    fn nq(&self) -> usize {
        self.model.nq()
    }

    /// Number of velocity coordinates (equal to nq).
    #[getter]
    fn nv(&self) -> usize {
        self.model.nv()
    }

    /// The link each body is (the child link of joint i, fixed links merged in): names
    /// the bodies of ``inertial_parameters`` and of ``with_payload(link=...)``. One per
    /// movable joint, mimic joints included (more than ``nv`` when there are any).
    #[getter]
    fn link_names(&self) -> Vec<String> {
        self.model.link_names.clone()
    }

    /// Independent movable joint names, in coordinate order (no mimic joint).
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.model.joint_names.clone()
    }

    /// Effort limits from the URDF, N·m or N, shape (nv,).
    #[getter]
    fn effort_limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.model.effort_limits)
    }

    /// Velocity limits from the URDF, rad/s or m/s, shape (nv,).
    #[getter]
    fn velocity_limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.model.velocity_limits)
    }

    /// Position limits, shape (nv, 2): lower, upper (±inf for continuous joints).
    #[getter]
    fn position_limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let m = &self.model;
        let v = m.lower_limits.iter().zip(&m.upper_limits).flat_map(|(l, u)| [*l, *u]).collect();
        to_numpy(py, v, &[m.nv(), 2])
    }

    /// Gravity in the world frame, m/s², shape (3,).
    #[getter]
    fn gravity_vector<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.model.gravity.as_slice())
    }

    fn __repr__(&self) -> String {
        format!("Robot(name={:?}, nv={}, joints={:?})", self.model.name, self.model.nv(), self.model.joint_names)
    }

    /// A copy with a payload on `link` (default the last body, the end
    /// effector): `mass` kg centred at `com` m in the link's URDF frame, with
    /// rotational inertia `inertia` (3×3, kg·m², about the centre; default 0).
    #[pyo3(signature = (mass, com=None, inertia=None, link=None))]
    fn with_payload(
        &self,
        py: Python<'_>,
        mass: &Bound<'_, PyAny>,
        com: Option<&Bound<'_, PyAny>>,
        inertia: Option<&Bound<'_, PyAny>>,
        link: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let repr = |o: &Bound<'_, PyAny>| o.repr().map(|r| r.to_string()).unwrap_or_default();
        let mass: f64 = mass.extract().map_err(|_| crate::errors::config_error(py, "mass", repr(mass), "a mass in kg (a number)"))?;
        let link: Option<String> = match link {
            None => None,
            Some(l) => Some(l.extract().map_err(|_| {
                crate::errors::config_error(py, "link", repr(l), &format!("a link name, one of {:?}", self.model.link_names))
            })?),
        };
        // Shapes here; values (finite, in range, symmetric) are the core's to check, naming the field.
        let c: [f64; 3] = match com {
            None => [0.0; 3],
            Some(obj) => match obj.extract::<Vec<f64>>() {
                Ok(v) if v.len() == 3 => [v[0], v[1], v[2]],
                _ => return Err(crate::errors::shape_error(py, "com", "(3,): x, y, z in m".into(), repr(obj))),
            },
        };
        let i: [[f64; 3]; 3] = match inertia {
            None => [[0.0; 3]; 3],
            Some(obj) => match obj.extract::<Vec<Vec<f64>>>() {
                Ok(rows) if rows.len() == 3 && rows.iter().all(|r| r.len() == 3) => {
                    [[rows[0][0], rows[0][1], rows[0][2]], [rows[1][0], rows[1][1], rows[1][2]], [rows[2][0], rows[2][1], rows[2][2]]]
                }
                _ => return Err(crate::errors::shape_error(py, "inertia", "(3, 3) kg·m²".into(), repr(obj))),
            },
        };
        let m = self.model.with_payload(mass, c, i, link.as_deref()).py(py)?;
        Ok(PyRobot { model: Arc::new(m) })
    }

    /// The inertial parameters θ (10 per body, ``len(link_names)`` bodies): per body [m, m c_x, m c_y, m c_z,
    /// I_xx, I_xy, I_yy, I_xz, I_yz, I_zz], c and I (about the body origin) in
    /// its link's URDF frame: Pinocchio's ``Inertia.toDynamicParameters()``,
    /// bodies in coordinate order. ``joint_torque_regressor(q, v, a) @ θ`` is ``rnea(q, v, a)``.
    fn inertial_parameters<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.model.inertial_parameters())
    }

    /// A copy with the inertial parameters θ (10 per body, as ``inertial_parameters``):
    /// an identified or adapted model. With ``require_physical`` (the default)
    /// a body that is not a physical rigid body (its pseudo-inertia not positive
    /// definite) is a ``ConfigError`` naming the link; without it, such a body is
    /// named in ``warnings`` (the bundled xArm6's own link2 and link3 are such bodies).
    #[pyo3(signature = (theta, require_physical=true))]
    fn with_inertial_parameters(&self, py: Python<'_>, theta: &Bound<'_, PyAny>, require_physical: bool) -> PyResult<Self> {
        let width = 10 * self.model.nb();
        let rows = crate::arrays::read_rows(py, theta, "theta", width)?;
        if rows.batched {
            return Err(crate::errors::shape_error(py, "theta", format!("({width},)"), format!("({}, {width})", rows.rows)));
        }
        Ok(PyRobot { model: Arc::new(self.model.with_inertial_parameters(&rows.values, require_physical).py(py)?) })
    }

    /// The joint-torque regressor Y(q, q̇, q̈), (nv, 10nb) for nb bodies, with
    /// ``Y @ inertial_parameters() == rnea(q, v, a)``; batched inputs (N, nv) give (N, nv, 10nb).
    /// With mimic joints, Y is Gᵀ times the tree's (G: the bodies' positions from the coordinates).
    fn joint_torque_regressor<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        v: &Bound<'py, PyAny>,
        a: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (q, v, a) = (self.rows(py, q, "q")?, self.rows(py, v, "v")?, self.rows(py, a, "a")?);
        let (rows, batched) = same_rows(py, &[("q", &q), ("v", &v), ("a", &a)])?;
        let (n, nb) = (self.model.nv(), self.model.nb());
        let width = n * 10 * nb;
        let out = for_each_row(py, &self.model, "joint_torque_regressor", rows, width, |m, d, r, out| {
            let s = r * n..(r + 1) * n;
            out.copy_from_slice(nop_core::joint_torque_regressor(m, d, &q.values[s.clone()], &v.values[s.clone()], &a.values[s])?);
            Ok(())
        })?;
        let shape = if batched { vec![rows, n, 10 * nb] } else { vec![n, 10 * nb] };
        to_numpy(py, out, &shape)
    }

    /// A copy with every link's mass and rotational inertia scaled: one factor
    /// for all, or one per body (``link_names``' order).
    fn with_scaled_inertias(&self, py: Python<'_>, scale: &Bound<'_, PyAny>) -> PyResult<Self> {
        let factors = per_body(py, scale, "scale", &self.model.link_names, "link", vec![1.0; self.model.nb()])?;
        Ok(PyRobot { model: Arc::new(self.model.with_scaled_inertias(&factors).py(py)?) })
    }

    /// A copy whose plant ODE applies joint friction: viscous `damping`
    /// (N·m·s/rad) and Coulomb `friction` (N·m) per joint, as numbers for all
    /// joints or lists; None takes the URDF's `<dynamics>` values. The Coulomb
    /// term is F_c tanh(q̇ / `velocity`), smooth for RK4.
    #[pyo3(signature = (damping=None, friction=None, velocity=0.1))]
    fn with_joint_friction(
        &self,
        py: Python<'_>,
        damping: Option<&Bound<'_, PyAny>>,
        friction: Option<&Bound<'_, PyAny>>,
        velocity: f64,
    ) -> PyResult<Self> {
        let names = &self.model.joint_names;
        let values = |v: Option<&Bound<'_, PyAny>>, what: &str, urdf: &Vec<f64>| -> PyResult<Vec<f64>> {
            match v {
                None => Ok(urdf.clone()),
                Some(v) => per_body(py, v, what, names, "joint", urdf.clone()),
            }
        };
        let (d, f) = (values(damping, "damping", &self.model.damping)?, values(friction, "friction", &self.model.friction)?);
        Ok(PyRobot { model: Arc::new(self.model.with_joint_friction(&d, &f, velocity).py(py)?) })
    }

    /// Plant RK4 sub-steps per step `dt` that keep its joint friction stable
    /// (`Config.plant_substeps`); 1 without friction.
    fn stable_substeps(&self, py: Python<'_>, dt: crate::args::Dt) -> PyResult<usize> {
        self.model.stable_substeps(dt.0).py(py)
    }

    /// The changes from the description, one JSON object each (payloads, scaled inertias, friction).
    #[getter]
    fn modifications(&self) -> Vec<String> {
        self.model.modifications.clone()
    }

    /// Viscous damping per joint (N·m·s/rad), from the URDF or `with_joint_friction`.
    #[getter]
    fn damping(&self) -> Vec<f64> {
        self.model.damping.clone()
    }

    /// Coulomb friction per joint (N·m), from the URDF or `with_joint_friction`.
    #[getter]
    fn friction(&self) -> Vec<f64> {
        self.model.friction.clone()
    }

    /// One RK4 step of length `dt` (s) of the plant ẋ = [q̇, forward_dynamics(q, q̇, τ)] from
    /// x = [q, q̇] (2nv,) with `tau` (nv,) held: nop's own plant step (`Dynamics::rk4_step`),
    /// for a loop of your own that needs nop's plant.
    fn rk4_step<'py>(&self, py: Python<'py>, x: Vec<f64>, tau: Vec<f64>, dt: crate::args::Dt) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let dt = dt.0;
        let n = self.model.nv();
        nop_core::error::check_len("x", x.len(), 2 * n).py(py)?;
        nop_core::error::check_len("tau", tau.len(), n).py(py)?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(crate::errors::config_error(py, "dt", dt, "a step > 0 s"));
        }
        let mut x = x;
        nop_core::sim::Dynamics::new(&self.model, dt).rk4_step(&mut x, &tau);
        Ok(PyArray1::from_vec(py, x))
    }

    /// The plant's forward dynamics q̈ = ABA(q, q̇, τ − τ_f(q̇)), with the joint
    /// friction τ_f of `with_joint_friction` (equal to `aba` without it).
    fn forward_dynamics<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        v: &Bound<'py, PyAny>,
        tau: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (q, v, tau) = (self.rows(py, q, "q")?, self.rows(py, v, "v")?, self.rows(py, tau, "tau")?);
        let (rows, batched) = same_rows(py, &[("q", &q), ("v", &v), ("tau", &tau)])?;
        let n = self.model.nv();
        let out = for_each_row(py, &self.model, "forward_dynamics", rows, n, |m, d, r, out| {
            let s = r * n..(r + 1) * n;
            // out holds τ − τ_f first, then q̈.
            m.joint_friction(&v.values[s.clone()], out);
            for (o, t) in out.iter_mut().zip(&tau.values[s.clone()]) {
                *o = t - *o;
            }
            let acc = nop_core::aba(m, d, &q.values[s.clone()], &v.values[s], out)?.to_vec();
            out.copy_from_slice(&acc);
            Ok(())
        })?;
        to_numpy(py, out, &self.shape(rows, batched, false))
    }

    /// Inverse dynamics τ = M(q)q̈ + C(q,q̇)q̇ + G(q). Inputs (nv,) or (N, nv).
    fn rnea<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        v: &Bound<'py, PyAny>,
        a: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (q, v, a) = (self.rows(py, q, "q")?, self.rows(py, v, "v")?, self.rows(py, a, "a")?);
        let (rows, batched) = same_rows(py, &[("q", &q), ("v", &v), ("a", &a)])?;
        let n = self.model.nv();
        let out = for_each_row(py, &self.model, "rnea", rows, n, |m, d, r, out| {
            let s = r * n..(r + 1) * n;
            out.copy_from_slice(nop_core::rnea(m, d, &q.values[s.clone()], &v.values[s.clone()], &a.values[s])?);
            Ok(())
        })?;
        to_numpy(py, out, &self.shape(rows, batched, false))
    }

    /// Forward dynamics q̈ = M(q)⁻¹(τ − C(q,q̇)q̇ − G(q)). Inputs (nv,) or (N, nv).
    fn aba<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        v: &Bound<'py, PyAny>,
        tau: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (q, v, tau) = (self.rows(py, q, "q")?, self.rows(py, v, "v")?, self.rows(py, tau, "tau")?);
        let (rows, batched) = same_rows(py, &[("q", &q), ("v", &v), ("tau", &tau)])?;
        let n = self.model.nv();
        let out = for_each_row(py, &self.model, "aba", rows, n, |m, d, r, out| {
            let s = r * n..(r + 1) * n;
            out.copy_from_slice(nop_core::aba(m, d, &q.values[s.clone()], &v.values[s.clone()], &tau.values[s])?);
            Ok(())
        })?;
        to_numpy(py, out, &self.shape(rows, batched, false))
    }

    /// Joint-space mass matrix M(q), (nv, nv) or (N, nv, nv). Input (nv,) or (N, nv).
    fn crba<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let q = self.rows(py, q, "q")?;
        let n = self.model.nv();
        let out = for_each_row(py, &self.model, "crba", q.rows, n * n, |m, d, r, out| {
            out.copy_from_slice(nop_core::crba(m, d, &q.values[r * n..(r + 1) * n])?);
            Ok(())
        })?;
        to_numpy(py, out, &self.shape(q.rows, q.batched, true))
    }

    /// Nonlinear effects C(q,q̇)q̇ + G(q). Inputs (nv,) or (N, nv).
    fn nonlinear_effects<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>, v: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let (q, v) = (self.rows(py, q, "q")?, self.rows(py, v, "v")?);
        let (rows, batched) = same_rows(py, &[("q", &q), ("v", &v)])?;
        let n = self.model.nv();
        let out = for_each_row(py, &self.model, "nonlinear_effects", rows, n, |m, d, r, out| {
            let s = r * n..(r + 1) * n;
            out.copy_from_slice(nop_core::nonlinear_effects(m, d, &q.values[s.clone()], &v.values[s])?);
            Ok(())
        })?;
        to_numpy(py, out, &self.shape(rows, batched, false))
    }

    /// Generalised gravity G(q). Input (nv,) or (N, nv).
    fn gravity<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let q = self.rows(py, q, "q")?;
        let n = self.model.nv();
        let out = for_each_row(py, &self.model, "gravity", q.rows, n, |m, d, r, out| {
            out.copy_from_slice(nop_core::gravity(m, d, &q.values[r * n..(r + 1) * n])?);
            Ok(())
        })?;
        to_numpy(py, out, &self.shape(q.rows, q.batched, false))
    }

    /// The torque limits τ_max (nv,) N·m the loop of `config` clips at: the URDF's effort
    /// limits with ``use_urdf_effort_limits``, else ``torque_limit`` for every joint (the
    /// core's one rule).
    fn torque_limits<'py>(&self, py: Python<'py>, config: &crate::params::PyConfig) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, config.inner.torque_limits(&self.model))
    }

    /// The input that holds the robot at rest at `q` (nv,): its gravity torque, clipped at
    /// ``torque_limits(config)``; what nop's delay lines hold before t = 0.
    fn holding_torque<'py>(&self, py: Python<'py>, config: &crate::params::PyConfig, q: Vec<f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let n = self.model.nv();
        nop_core::error::check_len("q", q.len(), n).py(py)?;
        let limits = config.inner.torque_limits(&self.model);
        let mut tau = vec![0.0; n];
        nop_core::sim::controller::holding_torque(&self.model, &mut Data::new(&self.model), &q, &limits, &mut tau).py(py)?;
        Ok(PyArray1::from_vec(py, tau))
    }

    /// nop's controller κ on a state `z` = [q, q̇] (2nv,) against `desired` = [q_d, q̇_d, q̈_d]
    /// (3nv,), with the gains and torque limits of `config`: the core's computed-torque law
    /// (`sim::controller::ComputedTorque::command_to`), the one the loops run.
    fn computed_torque<'py>(
        &self,
        py: Python<'py>,
        config: &crate::params::PyConfig,
        z: Vec<f64>,
        desired: Vec<f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let n = self.model.nv();
        nop_core::error::check_len("z", z.len(), 2 * n).py(py)?;
        nop_core::error::check_len("desired", desired.len(), 3 * n).py(py)?;
        let c = &config.inner;
        let mut controller = nop_core::sim::controller::ComputedTorque::new(c.kp, c.kd, c.torque_limits(&self.model));
        let mut tau = vec![0.0; n];
        controller.command_to(&self.model, &mut Data::new(&self.model), &desired, &z, &mut tau);
        Ok(PyArray1::from_vec(py, tau))
    }
}

impl crate::args::Named for PyRobot {
    const ARG: &'static str = "robot";
    const EXPECTED: &'static str = "a nop.Robot (nop.Robot.xarm6(), nop.Robot.from_urdf(path))";
}

//! `rally_swarm._core`: the Python binding of [`rally::runner::GymEnv`]. A thin layer: configs
//! resolve exactly as on the command line (built-in defaults <- scenario <- files <- `set`),
//! every number comes from the Rust environment, and arrays cross as numpy without per-agent
//! Python objects. [`Env`] is one environment (the PettingZoo class in `rally_swarm/__init__.py`
//! wraps it); [`VecEnv`] steps many on Rust threads with the GIL released.
//!
//! Errors: a bad config, level or action raises `ValueError` with the one-line message the CLI
//! prints (the key, or the agent, named); stepping a finished episode raises `RuntimeError`.

use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;

use rally::config::{Layers, resolve, scenario_names};
use rally::runner::{ActionError, GymEnv, GymStep, Level, thread_pool};

/// The layered config of the keyword arguments, resolved and validated.
fn load(
    config: Option<Vec<String>>,
    scenario: Option<String>,
    set: Vec<String>,
    level: &str,
) -> PyResult<(rally::config::Config, Level)> {
    let level: Level = level.parse().map_err(PyValueError::new_err)?;
    let layers = Layers {
        scenario,
        files: config.unwrap_or_default().into_iter().map(PathBuf::from).collect(),
        sets: set,
        sugar: Vec::new(),
    };
    let cfg = resolve(&layers).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok((cfg, level))
}

fn make(cfg: &rally::config::Config, level: Level) -> PyResult<GymEnv> {
    GymEnv::new(cfg, level).map_err(|e| PyValueError::new_err(format!("{e:#}")))
}

fn action_err(e: ActionError) -> PyErr {
    match e {
        ActionError::Done => PyRuntimeError::new_err(e.to_string()),
        other => PyValueError::new_err(other.to_string()),
    }
}

/// The reward components of a step as a dict (they add up to the reward).
fn parts<'py>(py: Python<'py>, s: &GymStep) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let p = &s.parts;
    for (k, v) in [
        ("completion", p.completion),
        ("formation", p.formation),
        ("navigation", p.navigation),
        ("enemy", p.enemy),
        ("collision", p.collision),
    ] {
        d.set_item(k, v)?;
    }
    d.set_item("steps", s.steps)?;
    d.set_item("targets_completed", s.completed)?;
    Ok(d)
}

/// Takes one learner step of `g` with `actions` (goals, or accelerations as x, y pairs).
fn step_one(g: &mut GymEnv, goals: &[i64], accel: &[[f64; 2]]) -> Result<GymStep, ActionError> {
    match g.level() {
        Level::High => g.step_goals(goals),
        Level::Low => g.step_accel(accel),
    }
}

/// (x, y) pairs of a flat sequence x0, y0, x1, y1, ... (an (..., 2) array in C order).
fn pairs(mut flat: impl Iterator<Item = f64>) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    while let (Some(x), Some(y)) = (flat.next(), flat.next()) {
        out.push([x, y]);
    }
    out
}

/// `m`'s value, also after a panic elsewhere (nothing here leaves an environment half-changed
/// across a panic: a step either ran or raised).
fn locked<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

fn owned<T>(m: &mut Mutex<T>) -> &mut T {
    m.get_mut().unwrap_or_else(PoisonError::into_inner)
}

/// One DS-CEFC environment. (The Mutex makes the class Sync, as PyO3 asks; `&mut self` methods
/// reach it without locking.)
#[pyclass(module = "rally_swarm._core")]
pub struct Env {
    inner: Mutex<GymEnv>,
}

#[pymethods]
impl Env {
    /// `Env(config=None, scenario=None, set=[], level="high")`: `config` is a TOML file or a
    /// list of them, `set` a list of "key=value" overrides, as the CLI's `--config`/`--set`.
    #[new]
    #[pyo3(signature = (config=None, scenario=None, set=Vec::new(), level="high"))]
    fn new(
        config: Option<Vec<String>>,
        scenario: Option<String>,
        set: Vec<String>,
        level: &str,
    ) -> PyResult<Self> {
        let (cfg, level) = load(config, scenario, set, level)?;
        Ok(Self { inner: Mutex::new(make(&cfg, level)?) })
    }

    /// Starts episode `seed` (the scene `rally eval` runs for that seed).
    fn reset(&mut self, seed: u64) {
        owned(&mut self.inner).reset(seed);
    }

    /// Every agent's observation, shape (num_agents, obs_dim), float32.
    fn observe<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let g = owned(&mut self.inner);
        let (n, d) = (g.num_agents(), g.obs_dim());
        let a = Array2::from_shape_vec((n, d), g.observe().to_vec())
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(a.into_pyarray(py))
    }

    /// The global state s, shape (state_dim,), float32.
    fn state<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        let mut s = Vec::new();
        owned(&mut self.inner).state(&mut s);
        Array1::from_vec(s).into_pyarray(py)
    }

    /// The goals the configured policy (`policy.kind`, the rules baseline by default) picks now.
    fn baseline_goals<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        let g: Vec<i64> = owned(&mut self.inner).baseline_goals().into_iter().map(|x| x as i64).collect();
        Array1::from_vec(g).into_pyarray(py)
    }

    /// High level: one decision window with `goals` (int, one per agent). Returns
    /// (reward, parts dict, done).
    fn step_goals<'py>(
        &mut self,
        py: Python<'py>,
        goals: PyReadonlyArray1<'py, i64>,
    ) -> PyResult<(f64, Bound<'py, PyDict>, bool)> {
        let g = owned(&mut self.inner);
        if g.level() != Level::High {
            return Err(PyValueError::new_err("step_goals needs level \"high\""));
        }
        let s = g.step_goals(goals.as_slice()?).map_err(action_err)?;
        Ok((s.reward, parts(py, &s)?, s.done))
    }

    /// Low level: one step with `accel` (float, shape (num_agents, 2), m/s^2). Returns
    /// (reward, parts dict, done).
    fn step_accel<'py>(
        &mut self,
        py: Python<'py>,
        accel: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<(f64, Bound<'py, PyDict>, bool)> {
        let g = owned(&mut self.inner);
        if g.level() != Level::Low {
            return Err(PyValueError::new_err("step_accel needs level \"low\""));
        }
        let shape = accel.shape();
        if shape.len() != 2 || shape[1] != 2 {
            return Err(PyValueError::new_err(format!(
                "accelerations must have shape (num_agents, 2), got {shape:?}"
            )));
        }
        let s = g.step_accel(&pairs(accel.as_array().iter().copied())).map_err(action_err)?;
        Ok((s.reward, parts(py, &s)?, s.done))
    }

    /// The arena now as an RGB array of shape (height, width, 3), uint8.
    #[pyo3(signature = (width=600, height=600))]
    fn render<'py>(&self, py: Python<'py>, width: u32, height: u32) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let rgb =
            locked(&self.inner).render((width, height)).map_err(|e| PyValueError::new_err(e.to_string()))?;
        let a = Array3::from_shape_vec((height as usize, width as usize, 3), rgb)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(a.into_pyarray(py))
    }

    /// The episode statistics so far (targets completed, collisions, ...) as JSON.
    fn info_json(&self) -> PyResult<String> {
        serde_json_string(locked(&self.inner).env().info())
    }

    #[getter]
    fn num_agents(&self) -> usize {
        locked(&self.inner).num_agents()
    }
    #[getter]
    fn num_goals(&self) -> usize {
        locked(&self.inner).num_goals()
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        locked(&self.inner).obs_dim()
    }
    #[getter]
    fn state_dim(&self) -> usize {
        locked(&self.inner).state_dim()
    }
    /// Learner steps in a full episode.
    #[getter]
    fn max_steps(&self) -> usize {
        locked(&self.inner).max_steps()
    }
    #[getter]
    fn max_accel(&self) -> f64 {
        locked(&self.inner).max_accel()
    }
    #[getter]
    fn level(&self) -> &'static str {
        match locked(&self.inner).level() {
            Level::High => "high",
            Level::Low => "low",
        }
    }
    /// The episode return so far, added up as `rally eval` does.
    #[getter]
    fn episode_return(&self) -> f64 {
        locked(&self.inner).episode_return()
    }
    #[getter]
    fn done(&self) -> bool {
        locked(&self.inner).done()
    }
    /// The seed of the episode (at first the config's `seed`, the first episode of `rally eval`).
    #[getter]
    fn seed(&self) -> u64 {
        locked(&self.inner).env().seed()
    }
    /// The simulation step the episode is at.
    #[getter]
    fn step_index(&self) -> usize {
        locked(&self.inner).env().step_index()
    }
}

fn serde_json_string<T: serde::Serialize>(v: &T) -> PyResult<String> {
    serde_json::to_string(v).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// The environments of a [`VecEnv`].
struct Batch {
    envs: Vec<GymEnv>,
    episodes: Vec<u64>,
    seed: u64,
    pool: Arc<rayon::ThreadPool>,
    returns: Vec<f64>,
}

impl Batch {
    fn reset_all(&mut self, seed: u64) {
        self.seed = seed;
        self.episodes.iter_mut().for_each(|e| *e = 0);
        let envs = &mut self.envs;
        self.pool.install(|| envs.par_iter_mut().enumerate().for_each(|(i, g)| g.reset(seed + i as u64)));
    }

    /// Every environment's observations, (n, agents, obs_dim).
    fn obs_array(&mut self) -> PyResult<Array3<f32>> {
        let (n, a, d) = (self.envs.len(), self.envs[0].num_agents(), self.envs[0].obs_dim());
        let mut out = vec![0.0f32; n * a * d];
        let envs = &mut self.envs;
        self.pool.install(|| {
            out.par_chunks_mut(a * d)
                .zip(envs.par_iter_mut())
                .for_each(|(chunk, g)| chunk.copy_from_slice(g.observe()))
        });
        Array3::from_shape_vec((n, a, d), out).map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    /// One learner step of every environment (goals or flat accelerations, environment after
    /// environment); finished ones are reset to their next seed and their returns kept.
    fn step(
        &mut self,
        goals: &[i64],
        accel: &[[f64; 2]],
        rewards: &mut [f64],
        dones: &mut [bool],
    ) -> Result<(), (usize, ActionError)> {
        let a = self.envs[0].num_agents();
        // Every action checked first, so that a bad one steps no environment.
        for (i, g) in self.envs.iter().enumerate() {
            match g.level() {
                Level::High => g.check_goals(&goals[i * a..(i + 1) * a]),
                Level::Low => g.check_accel(&accel[i * a..(i + 1) * a]),
            }
            .map_err(|e| (i, e))?;
        }
        let (seed, width) = (self.seed, self.envs.len() as u64);
        let envs = &mut self.envs;
        let episodes = &mut self.episodes;
        let finished: Result<Vec<Option<f64>>, (usize, ActionError)> = self.pool.install(|| {
            envs.par_iter_mut()
                .zip(episodes.par_iter_mut())
                .zip(rewards.par_iter_mut().zip(dones.par_iter_mut()))
                .enumerate()
                .map(|(i, ((g, k), (r, d)))| {
                    let s = match g.level() {
                        Level::High => step_one(g, &goals[i * a..(i + 1) * a], &[]),
                        Level::Low => step_one(g, &[], &accel[i * a..(i + 1) * a]),
                    }
                    .map_err(|e| (i, e))?;
                    *r = s.reward;
                    *d = s.done;
                    if !s.done {
                        return Ok(None);
                    }
                    let ret = g.episode_return();
                    *k += 1;
                    g.reset(seed + i as u64 + *k * width);
                    Ok(Some(ret))
                })
                .collect()
        });
        self.returns.extend(finished?.into_iter().flatten());
        Ok(())
    }
}

/// `n` environments stepped together on Rust threads. Environment i starts at seed
/// `seed + i`; when its episode ends it resets itself to the next unused seed (`seed + i +
/// k * n` for its k-th episode), and the observation returned is the new episode's first.
#[pyclass(module = "rally_swarm._core")]
pub struct VecEnv {
    batch: Mutex<Batch>,
}

#[pymethods]
impl VecEnv {
    /// `VecEnv(n, config=None, scenario=None, set=[], level="high", threads=0)`; threads 0 =
    /// one per core (`RAYON_NUM_THREADS` when set).
    #[new]
    #[pyo3(signature = (n, config=None, scenario=None, set=Vec::new(), level="high", threads=0))]
    fn new(
        n: usize,
        config: Option<Vec<String>>,
        scenario: Option<String>,
        set: Vec<String>,
        level: &str,
        threads: usize,
    ) -> PyResult<Self> {
        if n == 0 {
            return Err(PyValueError::new_err("VecEnv needs n >= 1 environments"));
        }
        let (cfg, level) = load(config, scenario, set, level)?;
        let envs = (0..n).map(|_| make(&cfg, level)).collect::<PyResult<Vec<_>>>()?;
        let seed = envs[0].env().seed();
        let pool = thread_pool(threads, "vecenv").map_err(|e| PyValueError::new_err(format!("{e:#}")))?;
        let mut batch = Batch { envs, episodes: vec![0; n], seed, pool, returns: Vec::new() };
        batch.reset_all(seed);
        Ok(Self { batch: Mutex::new(batch) })
    }

    /// Resets environment i to `seed + i`; returns the observations, shape (n, agents, obs_dim).
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let b = owned(&mut self.batch);
        let obs = py.allow_threads(|| {
            b.reset_all(seed);
            b.obs_array()
        })?;
        Ok(obs.into_pyarray(py))
    }

    /// One learner step of every environment: goals (int64, shape (n, agents)) at the high
    /// level, accelerations (float64, shape (n, agents, 2)) at the low level. Returns
    /// (observations (n, agents, obs_dim), rewards (n,), dones (n,)); finished environments
    /// are reset (their returns are in `final_returns`).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray3<f32>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<bool>>)> {
        let b = owned(&mut self.batch);
        let (n, a) = (b.envs.len(), b.envs[0].num_agents());
        let (goals, accel): (Vec<i64>, Vec<[f64; 2]>) = match b.envs[0].level() {
            Level::High => {
                let x: PyReadonlyArray2<i64> = actions.extract()?;
                if x.shape() != [n, a] {
                    return Err(PyValueError::new_err(format!(
                        "goals must have shape ({n}, {a}), got {:?}",
                        x.shape()
                    )));
                }
                (x.as_array().iter().copied().collect(), Vec::new())
            }
            Level::Low => {
                let x: PyReadonlyArray3<f64> = actions.extract()?;
                if x.shape() != [n, a, 2] {
                    return Err(PyValueError::new_err(format!(
                        "accelerations must have shape ({n}, {a}, 2), got {:?}",
                        x.shape()
                    )));
                }
                (Vec::new(), pairs(x.as_array().iter().copied()))
            }
        };
        let mut rewards = vec![0.0; n];
        let mut dones = vec![false; n];
        let obs = py.allow_threads(|| {
            b.step(&goals, &accel, &mut rewards, &mut dones)
                .map_err(|(i, e)| PyValueError::new_err(format!("environment {i}: {e}")))?;
            b.obs_array()
        })?;
        Ok((
            obs.into_pyarray(py),
            Array1::from_vec(rewards).into_pyarray(py),
            Array1::from_vec(dones).into_pyarray(py),
        ))
    }

    /// The returns of the episodes finished since the last call, in the order they finished
    /// (environments finishing in one step: by index).
    fn final_returns<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from_vec(std::mem::take(&mut owned(&mut self.batch).returns)).into_pyarray(py)
    }

    fn __len__(&self) -> usize {
        locked(&self.batch).envs.len()
    }
    #[getter]
    fn num_agents(&self) -> usize {
        locked(&self.batch).envs[0].num_agents()
    }
    #[getter]
    fn num_goals(&self) -> usize {
        locked(&self.batch).envs[0].num_goals()
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        locked(&self.batch).envs[0].obs_dim()
    }
    #[getter]
    fn max_steps(&self) -> usize {
        locked(&self.batch).envs[0].max_steps()
    }
}

/// The built-in scenario names.
#[pyfunction(name = "scenario_names")]
fn scenarios() -> Vec<&'static str> {
    scenario_names()
}

/// The extension module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Env>()?;
    m.add_class::<VecEnv>()?;
    m.add_function(wrap_pyfunction!(scenarios, m)?)?;
    Ok(())
}

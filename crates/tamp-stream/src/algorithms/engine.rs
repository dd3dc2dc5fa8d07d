//! State shared by the incremental and focused algorithms: the real objects with their
//! values, the real (evaluated) facts, the table of stream instances, statistics, and the
//! evaluation of one instance with panic, arity and finiteness checks.

use super::TampProblem;
use crate::error::{Error, StreamError};
use crate::fxhash::{mix64, stable_str_hash, FxMap};
use crate::ground::join::{join, FactStore, JoinSpec, UNBOUND};
use crate::ground::{ground, CostOracle, GroundOptions, Task};
use crate::model::{FuncId, FuncKind, GroundAtom, ObjId, PredId, Universe};
use crate::normalize::{normalize, LAtom, LTerm};
use crate::stream::{
    format_values, Feedback, PlanContext, StreamRegistry, StreamStats, Value, ValueKey,
};
use crate::validate::StrAtom;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::Instant;

/// One stream instance: a stream applied to fixed real inputs.
pub(crate) struct Instance {
    pub stream: u32,
    pub inputs: Box<[ObjId]>,
    pub imp: Option<Box<dyn crate::stream::StreamInstance>>,
    pub calls: u32,
    pub exhausted: bool,
    /// Evaluated since the last reset (focused algorithm): excluded from optimism.
    pub disabled: bool,
    pub outputs: Vec<Box<[ObjId]>>,
    /// Depth of stream applications below its inputs.
    pub level: u32,
}

/// Real objects, facts and stream instances.
pub(crate) struct Engine<'a> {
    pub p: &'a TampProblem,
    reg: &'a StreamRegistry,
    pub universe: Universe,
    pub values: Vec<Value>,
    value_index: FxMap<ValueKey, ObjId>,
    /// Level of each object (0 for the problem's objects).
    pub obj_level: Vec<u32>,
    pub facts: FactStore,
    pub fact_list: Vec<GroundAtom>,
    pub instances: Vec<Instance>,
    index: FxMap<(u32, Box<[ObjId]>), u32>,
    pub stats: Vec<StreamStats>,
    disc_old: Vec<u32>,
    disc_first: bool,
    cost_cache: FxMap<(FuncId, Box<[ObjId]>), Option<f64>>,
    seed: u64,
    pub deadline: Option<Instant>,
    pub evaluations: u64,
    name_counter: u32,
    pub stream_seconds: f64,
}

fn panic_message(e: Box<dyn std::any::Any + Send>) -> String {
    if let Some(s) = e.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = e.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic payload".to_string()
    }
}

pub(crate) fn ground_atom(a: &LAtom, binding: &[ObjId]) -> GroundAtom {
    GroundAtom::new(
        a.pred,
        a.args
            .iter()
            .map(|t| match *t {
                LTerm::Var(v) => binding[v as usize],
                LTerm::Obj(o) => o,
            })
            .collect::<Vec<_>>(),
    )
}

/// The input tuples of every stream whose domain atoms hold in `store`, restricted to those
/// using at least one atom added between the snapshots `old` and `cur` (semi-naive); with
/// `first`, streams with an empty domain are included too.
pub(crate) fn stream_bindings(
    streams: &[crate::stream::StreamInfo],
    store: &FactStore,
    universe: &Universe,
    old: &[u32],
    cur: &[u32],
    first: bool,
) -> Vec<(u32, Vec<ObjId>)> {
    let mut found: Vec<(u32, Vec<ObjId>)> = Vec::new();
    for (si, s) in streams.iter().enumerate() {
        let bind: Vec<u32> = (0..s.n_inputs as u32).collect();
        let mut binding = vec![UNBOUND; s.var_types.len()];
        let mut emit = |b: &[ObjId]| {
            found.push((si as u32, b[..s.n_inputs].to_vec()));
            true
        };
        if s.domain.is_empty() {
            if first {
                let spec = JoinSpec {
                    atoms: &[],
                    ranges: &[],
                    bind: &bind,
                    var_types: &s.var_types,
                };
                join(store, universe, &spec, &mut binding, &mut emit);
            }
            continue;
        }
        for i in 0..s.domain.len() {
            let pi = s.domain[i].pred as usize;
            if old[pi] == cur[pi] {
                continue;
            }
            let ranges: Vec<(u32, u32)> = s
                .domain
                .iter()
                .enumerate()
                .map(|(j, a)| {
                    let p = a.pred as usize;
                    match j.cmp(&i) {
                        std::cmp::Ordering::Less => (0, old[p]),
                        std::cmp::Ordering::Equal => (old[p], cur[p]),
                        std::cmp::Ordering::Greater => (0, cur[p]),
                    }
                })
                .collect();
            let spec = JoinSpec {
                atoms: &s.domain,
                ranges: &ranges,
                bind: &bind,
                var_types: &s.var_types,
            };
            join(store, universe, &spec, &mut binding, &mut emit);
        }
    }
    found
}

impl<'a> Engine<'a> {
    /// Sets up the initial objects and facts; checks that every declaration has an
    /// implementation and vice versa.
    pub fn new(
        p: &'a TampProblem,
        reg: &'a StreamRegistry,
        seed: u64,
        deadline: Option<Instant>,
    ) -> Result<Self, Error> {
        p.check_registry(reg)?;
        let universe = p.problem.universe.clone();
        let n_preds = p.domain.preds.len();
        let mut e = Engine {
            p,
            reg,
            value_index: FxMap::default(),
            obj_level: vec![0; universe.len()],
            values: p.values.clone(),
            universe,
            facts: FactStore::new(n_preds),
            fact_list: Vec::new(),
            instances: Vec::new(),
            index: FxMap::default(),
            stats: vec![StreamStats::default(); p.streams.len()],
            disc_old: vec![0; n_preds],
            disc_first: true,
            cost_cache: FxMap::default(),
            seed,
            deadline,
            evaluations: 0,
            name_counter: 0,
            stream_seconds: 0.0,
        };
        for (o, v) in e.values.iter().enumerate() {
            e.value_index.entry(v.key()).or_insert(o as ObjId);
        }
        for a in &p.problem.init {
            e.add_fact(a.clone());
        }
        Ok(e)
    }

    /// Adds a real fact; returns true if new.
    pub fn add_fact(&mut self, a: GroundAtom) -> bool {
        if self.facts.insert(a.pred, &a.args) {
            self.fact_list.push(a);
            true
        } else {
            false
        }
    }

    /// Whether the time is up.
    pub fn timed_out(&self) -> bool {
        self.deadline.is_some_and(|d| Instant::now() >= d)
    }

    /// The instance for `stream` on `inputs`, created if new.
    pub fn instance_for(&mut self, stream: u32, inputs: &[ObjId]) -> u32 {
        if let Some(&i) = self.index.get(&(stream, inputs.into())) {
            return i;
        }
        let level = inputs
            .iter()
            .map(|&o| self.obj_level[o as usize])
            .max()
            .unwrap_or(0);
        let id = self.instances.len() as u32;
        self.instances.push(Instance {
            stream,
            inputs: inputs.into(),
            imp: None,
            calls: 0,
            exhausted: false,
            disabled: false,
            outputs: Vec::new(),
            level,
        });
        self.index.insert((stream, inputs.into()), id);
        id
    }

    /// Looks an instance up without creating it.
    pub fn find_instance(&self, stream: u32, inputs: &[ObjId]) -> Option<u32> {
        self.index.get(&(stream, inputs.into())).copied()
    }

    /// Whether the domain facts of `stream` hold for `inputs` among the real facts.
    pub fn domain_holds(&self, stream: u32, inputs: &[ObjId]) -> bool {
        let info = &self.p.streams[stream as usize];
        info.domain.iter().all(|a| {
            let g = ground_atom(a, inputs);
            self.facts.contains(g.pred, &g.args)
        })
    }

    /// Creates the instances whose domain facts became true since the last call
    /// (semi-naive join over the real facts). Returns the new instance ids.
    pub fn discover(&mut self) -> Vec<u32> {
        let n = self.facts.n_preds();
        let cur: Vec<u32> = (0..n as PredId)
            .map(|p| self.facts.count(p) as u32)
            .collect();
        let found = stream_bindings(
            &self.p.streams,
            &self.facts,
            &self.universe,
            &self.disc_old,
            &cur,
            self.disc_first,
        );
        self.disc_old = cur;
        self.disc_first = false;
        let before = self.instances.len();
        for (s, inputs) in found {
            self.instance_for(s, &inputs);
        }
        (before as u32..self.instances.len() as u32).collect()
    }

    /// Evaluates tests (all of them, or only the eager ones) on real inputs until no new
    /// instance appears.
    pub fn evaluate_tests(&mut self, eager_only: bool) -> Result<(), Error> {
        loop {
            self.discover();
            let pending: Vec<u32> = (0..self.instances.len() as u32)
                .filter(|&i| {
                    let inst = &self.instances[i as usize];
                    let info = &self.p.streams[inst.stream as usize];
                    info.is_test()
                        && (!eager_only || info.eager)
                        && inst.calls == 0
                        && !inst.exhausted
                })
                .collect();
            if pending.is_empty() {
                return Ok(());
            }
            for i in pending {
                self.evaluate(i)?;
            }
        }
    }

    fn intern(&mut self, v: Value, types: &[u32], level: u32, var: &str) -> ObjId {
        let key = v.key();
        if let Some(&o) = self.value_index.get(&key) {
            self.universe.add_types(o, types);
            return o;
        }
        self.name_counter += 1;
        let name = format!("#{}{}", var.trim_start_matches('?'), self.name_counter);
        let o = self.universe.add(&name, types);
        self.values.push(v);
        self.obj_level.push(level);
        self.value_index.insert(key, o);
        o
    }

    fn input_values(&self, inst: u32) -> Vec<Value> {
        self.instances[inst as usize]
            .inputs
            .iter()
            .map(|&o| self.values[o as usize].clone())
            .collect()
    }

    /// Calls an instance once. Returns the output tuples (as objects) it yielded; their
    /// certified facts are added to the real facts.
    pub fn evaluate(&mut self, id: u32) -> Result<Vec<Box<[ObjId]>>, Error> {
        let (stream, calls, exhausted) = {
            let i = &self.instances[id as usize];
            (i.stream, i.calls, i.exhausted)
        };
        if exhausted {
            return Ok(Vec::new());
        }
        let info = &self.p.streams[stream as usize];
        let name = info.decl.name.clone();
        let inputs = self.input_values(id);
        let t0 = Instant::now();
        let mut imp = match self.instances[id as usize].imp.take() {
            Some(imp) => imp,
            None => {
                let reg = self
                    .reg
                    .streams
                    .get(&name)
                    .ok_or_else(|| StreamError::NotRegistered { name: name.clone() })?;
                let mut seed = mix64(self.seed ^ stable_str_hash(&name));
                for &o in self.instances[id as usize].inputs.iter() {
                    seed = mix64(seed ^ stable_str_hash(self.universe.name(o)));
                }
                self.stats[stream as usize].instances += 1;
                catch_unwind(AssertUnwindSafe(|| reg.imp.instantiate(&inputs, seed))).map_err(
                    |e| StreamError::Panicked {
                        stream: name.clone(),
                        inputs: format_values(&inputs),
                        message: panic_message(e),
                    },
                )?
            }
        };
        let outputs_so_far = self.instances[id as usize].outputs.len() as u32;
        if calls > 0 && outputs_so_far > 0 {
            let last: Vec<Value> = self.instances[id as usize]
                .outputs
                .last()
                .expect("non-empty")
                .iter()
                .map(|&o| self.values[o as usize].clone())
                .collect();
            let fb = Feedback::Rejected {
                last,
                yielded: outputs_so_far,
            };
            catch_unwind(AssertUnwindSafe(|| imp.feedback(&fb))).map_err(|e| {
                StreamError::Panicked {
                    stream: name.clone(),
                    inputs: format_values(&inputs),
                    message: panic_message(e),
                }
            })?;
        }
        let ctx = PlanContext {
            calls,
            deadline: self.deadline,
        };
        let result = catch_unwind(AssertUnwindSafe(|| imp.next_batch(&ctx)));
        let seconds = t0.elapsed().as_secs_f64();
        self.stream_seconds += seconds;
        let st = &mut self.stats[stream as usize];
        st.calls += 1;
        st.seconds += seconds;
        self.evaluations += 1;
        let batch = result.map_err(|e| StreamError::Panicked {
            stream: name.clone(),
            inputs: format_values(&inputs),
            message: panic_message(e),
        })?;
        self.instances[id as usize].imp = Some(imp);
        self.instances[id as usize].calls += 1;
        if batch.exhausted {
            self.instances[id as usize].exhausted = true;
        }
        let n_in = info.n_inputs;
        let n_out = info.var_types.len() - n_in;
        for tuple in &batch.outputs {
            if tuple.len() != n_out {
                return Err(StreamError::WrongArity {
                    stream: name,
                    expected: n_out,
                    got: tuple.len(),
                }
                .into());
            }
            for (k, v) in tuple.iter().enumerate() {
                if let Value::Real(x) = v {
                    if x.iter().any(|c| !c.is_finite()) {
                        return Err(StreamError::NonFinite {
                            stream: name,
                            output: k,
                            value: x.clone(),
                        }
                        .into());
                    }
                }
            }
        }
        let level = self.instances[id as usize].level + 1;
        let mut produced = Vec::new();
        for tuple in batch.outputs {
            let mut binding: Vec<ObjId> = self.instances[id as usize].inputs.to_vec();
            for (k, v) in tuple.into_iter().enumerate() {
                let types = info.var_types[n_in + k].clone();
                let var = info.decl.outputs[k].name.clone();
                binding.push(self.intern(v, &types, level, &var));
            }
            for a in &info.certified {
                self.add_fact(ground_atom(a, &binding));
            }
            let out: Box<[ObjId]> = binding[n_in..].into();
            self.instances[id as usize].outputs.push(out.clone());
            produced.push(out);
        }
        let st = &mut self.stats[stream as usize];
        st.outputs += produced.len() as u64;
        if !produced.is_empty() {
            st.successes += 1;
        }
        Ok(produced)
    }

    /// Tells the instance that produced `output` that `failed_stream` failed on it.
    pub fn feedback_downstream(
        &mut self,
        producer: u32,
        output: &[ObjId],
        failed_stream: &str,
    ) -> Result<(), Error> {
        let values: Vec<Value> = output
            .iter()
            .map(|&o| self.values[o as usize].clone())
            .collect();
        let stream = self.instances[producer as usize].stream;
        self.stats[stream as usize].skeleton_failures += 1;
        if let Some(imp) = self.instances[producer as usize].imp.as_mut() {
            let fb = Feedback::DownstreamFailure {
                output: values.clone(),
                stream: failed_stream.to_string(),
            };
            let name = self.p.streams[stream as usize].decl.name.clone();
            catch_unwind(AssertUnwindSafe(|| imp.feedback(&fb))).map_err(|e| {
                StreamError::Panicked {
                    stream: name,
                    inputs: format_values(&values),
                    message: panic_message(e),
                }
            })?;
        }
        Ok(())
    }

    /// The value of a cost function on real objects (cached).
    pub fn real_cost(&mut self, func: FuncId, args: &[ObjId]) -> Result<Option<f64>, Error> {
        let key = (func, Box::<[ObjId]>::from(args));
        if let Some(v) = self.cost_cache.get(&key) {
            return Ok(*v);
        }
        let info = &self.p.domain.funcs[func as usize];
        let v = match info.kind {
            FuncKind::Static | FuncKind::TotalCost => self.p.problem.func_values.get(&key).copied(),
            FuncKind::Stream => {
                let decl = self.p.functions.iter().find(|f| f.name == info.name);
                let holds = decl.is_none_or(|d| {
                    d.domain.iter().all(|a| {
                        let g = ground_atom(a, args);
                        self.facts.contains(g.pred, &g.args)
                    })
                });
                if !holds {
                    None
                } else {
                    let reg = self.reg.costs.get(&info.name).ok_or_else(|| {
                        StreamError::NotRegistered {
                            name: info.name.clone(),
                        }
                    })?;
                    let vals: Vec<Value> = args
                        .iter()
                        .map(|&o| self.values[o as usize].clone())
                        .collect();
                    let r = catch_unwind(AssertUnwindSafe(|| (reg.imp)(&vals))).map_err(|e| {
                        StreamError::Panicked {
                            stream: info.name.clone(),
                            inputs: format_values(&vals),
                            message: panic_message(e),
                        }
                    })?;
                    if let Some(c) = r {
                        if !c.is_finite() || c < 0.0 {
                            return Err(StreamError::BadCost {
                                function: info.name.clone(),
                                inputs: format_values(&vals),
                                value: c,
                            }
                            .into());
                        }
                    }
                    r
                }
            }
        };
        self.cost_cache.insert(key, v);
        Ok(v)
    }

    /// Grounds the problem over `universe` and `init` (real objects, plus optimistic
    /// objects with ids >= `first_optimistic` whose costs are the optimistic bounds).
    pub fn ground_over(
        &mut self,
        universe: &Universe,
        init: &[GroundAtom],
        first_optimistic: ObjId,
    ) -> Result<Task, Error> {
        let normal = normalize(&self.p.domain, universe, &self.p.problem.ast.goal)?;
        struct Oracle<'e, 'a> {
            eng: &'e mut Engine<'a>,
            first_optimistic: ObjId,
        }
        impl CostOracle for Oracle<'_, '_> {
            fn cost(&mut self, func: FuncId, args: &[ObjId]) -> Result<Option<f64>, Error> {
                if args.iter().any(|&o| o >= self.first_optimistic) {
                    let info = &self.eng.p.domain.funcs[func as usize];
                    return Ok(Some(
                        self.eng
                            .reg
                            .costs
                            .get(&info.name)
                            .map_or(0.0, |c| c.optimistic),
                    ));
                }
                self.eng.real_cost(func, args)
            }
        }
        let use_costs = self.p.problem.use_costs;
        let dm = &self.p.domain;
        let mut oracle = Oracle {
            eng: self,
            first_optimistic,
        };
        ground(
            dm,
            universe,
            init,
            &normal,
            use_costs,
            &mut oracle,
            &GroundOptions::default(),
        )
    }

    /// Grounds the real problem.
    pub fn ground_real(&mut self) -> Result<Task, Error> {
        let universe = self.universe.clone();
        let init = self.fact_list.clone();
        let first = universe.len() as ObjId;
        self.ground_over(&universe, &init, first)
    }

    /// Objects, facts and costs as strings, for the independent validator.
    pub fn evidence(&self) -> Evidence {
        let dm = &self.p.domain;
        let u = &self.universe;
        let objects = (0..u.len() as ObjId)
            .map(|o| {
                (
                    u.name(o).to_string(),
                    u.declared_types(o)
                        .iter()
                        .map(|&t| dm.types.name(t).to_string())
                        .collect(),
                )
            })
            .collect();
        let facts = self
            .fact_list
            .iter()
            .map(|a| {
                (
                    dm.preds[a.pred as usize].name.clone(),
                    a.args.iter().map(|&o| u.name(o).to_string()).collect(),
                )
            })
            .collect();
        let mut costs: Vec<(StrAtom, f64)> = self
            .p
            .problem
            .func_values
            .iter()
            .map(|((f, args), v)| {
                (
                    (
                        dm.funcs[*f as usize].name.clone(),
                        args.iter().map(|&o| u.name(o).to_string()).collect(),
                    ),
                    *v,
                )
            })
            .collect();
        for ((f, args), v) in &self.cost_cache {
            if let Some(v) = v {
                costs.push((
                    (
                        dm.funcs[*f as usize].name.clone(),
                        args.iter().map(|&o| u.name(o).to_string()).collect(),
                    ),
                    *v,
                ));
            }
        }
        costs.sort_by(|a, b| a.0.cmp(&b.0));
        Evidence {
            objects,
            facts,
            costs,
        }
    }

    /// Builds a plan from ground actions of a task over the real universe.
    pub fn plan_from(&self, task: &Task, actions: &[u32], cost: f64) -> super::TampPlan {
        let steps = actions
            .iter()
            .map(|&a| {
                let act = &task.actions[a as usize];
                super::TampStep {
                    step: crate::validate::PlanStep {
                        action: self.p.domain.ast.actions[act.action as usize].name.clone(),
                        args: act
                            .args
                            .iter()
                            .map(|&o| self.universe.name(o).to_string())
                            .collect(),
                    },
                    values: act
                        .args
                        .iter()
                        .map(|&o| self.values[o as usize].clone())
                        .collect(),
                }
            })
            .collect();
        super::TampPlan { steps, cost }
    }

    /// Fills the run statistics that the engine knows.
    pub fn finish_stats(&self, stats: &mut super::RunStats, start: Instant) {
        stats.evaluations = self.evaluations;
        stats.streams = self.named_stats();
        stats.objects = self.universe.len();
        stats.facts = self.fact_list.len();
        stats.stream_seconds = self.stream_seconds;
        stats.seconds = start.elapsed().as_secs_f64();
    }

    /// Per-stream statistics with names.
    pub fn named_stats(&self) -> Vec<(String, StreamStats)> {
        self.p
            .streams
            .iter()
            .zip(&self.stats)
            .map(|(s, st)| (s.decl.name.clone(), st.clone()))
            .collect()
    }

    /// Deterministic evaluation-order key (Simon & Kadane's ratio for a sequence of
    /// independent tests: overhead / P(failure)); smaller first.
    pub fn order_key(&self, inst: u32) -> f64 {
        let s = self.instances[inst as usize].stream as usize;
        let name = &self.p.streams[s].decl.name;
        let overhead = self.reg.streams.get(name).map_or(1.0, |r| r.overhead);
        overhead / (1.0 - self.stats[s].p_success())
    }

    /// Expected effort of one call (declared overhead / P(success)), used to pick the
    /// cheapest way to certify a fact.
    pub fn effort(&self, stream: u32) -> f64 {
        let name = &self.p.streams[stream as usize].decl.name;
        let overhead = self.reg.streams.get(name).map_or(1.0, |r| r.overhead);
        overhead / self.stats[stream as usize].p_success()
    }
}

/// What the validator needs to check a plan with stream-generated objects.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Evidence {
    /// Objects with their type names.
    pub objects: Vec<(String, Vec<String>)>,
    /// All real facts (initial and certified).
    pub facts: Vec<StrAtom>,
    /// Known cost-function values.
    pub costs: Vec<(StrAtom, f64)>,
}

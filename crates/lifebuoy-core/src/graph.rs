//! A network executed from any darknet cfg's layer list.

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use burn::prelude::*;

use crate::darknet::{ConvSpec, LayerKind, NetworkSpec, ParseConfig, WeightsHeader};
use crate::error::{Error, InputError, WeightsError};
use crate::nn::buffers::{BufferPool, recycle};
use crate::nn::ops::{
    darknet_max_pool, downsample_sum, global_avg_pool, route, shortcut, upsample_nearest, widened,
};
use crate::nn::{
    ConvBlock, ConvBlockConfig, ConvSource, DarknetWeights, Precision, RandomInit, activate,
};

/// The [`ConvBlockConfig`] of a darknet `[convolutional]` layer with `in_channels` inputs.
pub fn conv_block_config(conv: &ConvSpec, in_channels: usize) -> ConvBlockConfig {
    ConvBlockConfig::new(in_channels, conv.filters, conv.size)
        .with_stride([conv.stride_y, conv.stride_x])
        .with_padding(conv.padding)
        .with_dilation(conv.dilation)
        .with_groups(conv.groups)
        .with_activation(conv.activation)
}

/// The conv blocks of `spec`, in darknet order, from `source`.
fn build_convs(
    spec: &NetworkSpec,
    source: &mut impl ConvSource,
) -> Result<Vec<ConvBlock>, WeightsError> {
    spec.layers
        .iter()
        .filter_map(|layer| match &layer.kind {
            LayerKind::Conv(conv) => Some(source.conv(conv, layer.input.c)),
            _ => None,
        })
        .collect()
}

/// Execution plan derived from a [`NetworkSpec`]: which conv block each layer uses and when
/// each layer's output can be dropped.
#[derive(Debug, Clone)]
struct Plan {
    spec: NetworkSpec,
    /// `conv_index[layer]`: index into `convs` for conv layers.
    conv_index: Vec<Option<usize>>,
    /// `last_use[layer]`: the last layer that reads this layer's output by index (a route,
    /// shortcut or scale_channels; `n` for the heads, kept to the end), itself if none. The
    /// next layer's implicit read is not counted: it gets the output moved in, so a buffer
    /// that nothing else reads is uniquely owned there and can be reused in place.
    last_use: Vec<usize>,
    /// The layers whose outputs are the raw yolo heads (the inputs of `[yolo]` layers).
    head_sources: Vec<usize>,
    /// `bf16_out[layer]`: the conv layer writes a bf16 map (`nn::cpu_maps`), as every layer
    /// that reads its output takes one as it is (set by `DarknetNetwork::set_precision`).
    bf16_out: Vec<bool>,
}

impl Plan {
    fn new(spec: NetworkSpec) -> Self {
        let n = spec.layers.len();
        let mut conv_index = vec![None; n];
        let mut convs = 0;
        let mut last_use: Vec<usize> = (0..n).collect();
        let mut head_sources = Vec::new();
        for layer in &spec.layers {
            let i = layer.index;
            let reads: Vec<usize> = match &layer.kind {
                LayerKind::Route(r) => r.layers.clone(),
                LayerKind::Shortcut(s) => s.from.clone(),
                LayerKind::ScaleChannels(s) => vec![s.from],
                _ => vec![],
            };
            for r in reads {
                last_use[r] = last_use[r].max(i);
            }
            if let LayerKind::Conv(_) = layer.kind {
                conv_index[i] = Some(convs);
                convs += 1;
            }
            if let LayerKind::Yolo(_) = layer.kind {
                head_sources.push(i);
            }
        }
        // A yolo layer's output is its input; keep it to the end.
        for &h in &head_sources {
            last_use[h] = n;
        }
        Self {
            bf16_out: vec![false; n],
            spec,
            conv_index,
            last_use,
            head_sources,
        }
    }

    /// For each layer, whether it is a conv layer whose output is best kept in bf16: its block
    /// runs in bf16 (`bf16_conv`) and each layer that reads the output takes a bf16 map as it
    /// is: a bf16 conv, a route, a shortcut, a max pool, an upsample by a scale of 1. (A bf16 map is
    /// widened, exactly, for any other layer; this only saves the round trip.)
    fn bf16_outputs(&self, bf16_conv: impl Fn(usize) -> bool) -> Vec<bool> {
        let layers = &self.spec.layers;
        let takes_bf16 = |reader: usize| match layers.get(reader).map(|l| &l.kind) {
            Some(LayerKind::Conv(_)) => bf16_conv(reader),
            Some(LayerKind::Route(_) | LayerKind::Shortcut(_) | LayerKind::MaxPool(_)) => true,
            Some(LayerKind::Upsample(u)) => !u.reverse && u.scale == 1.0,
            _ => false,
        };
        layers
            .iter()
            .map(|layer| {
                let i = layer.index;
                if !bf16_conv(i) || self.head_sources.contains(&i) {
                    return false;
                }
                // The next layer reads this output implicitly unless it is a route.
                let next_reads = !matches!(
                    layers.get(i + 1).map(|l| &l.kind),
                    Some(LayerKind::Route(_)) | None
                );
                let by_index = layers[i + 1..].iter().filter(|l| match &l.kind {
                    LayerKind::Route(r) => r.layers.contains(&i),
                    LayerKind::Shortcut(s) => s.from.contains(&i),
                    LayerKind::ScaleChannels(s) => s.from == i,
                    _ => false,
                });
                (!next_reads || takes_bf16(i + 1)) && by_index.map(|l| l.index).all(takes_bf16)
            })
            .collect()
    }
}

/// A darknet network: the conv blocks (Burn modules, in darknet order) plus the layer graph.
#[derive(Module, Debug)]
pub struct DarknetNetwork {
    /// The convolution blocks in darknet order (layer order of `[convolutional]` sections).
    pub convs: Vec<ConvBlock>,
    #[module(skip)]
    plan: Plan,
    /// Feature-map buffers freed by one pass, reused by the next layers and frames.
    #[module(skip)]
    buffers: Arc<BufferPool>,
    /// Which threads run a pass, and whether they spin between layers.
    #[module(skip)]
    execution: ExecutionPolicy,
}

/// How a forward pass on the CPU backend uses rayon's threads.
///
/// By default a pass on the CPU backend runs on a pool of the crate's own, as many workers as
/// rayon's global pool has (`RAYON_NUM_THREADS`, else one per core), each bound to its own share of the CPUs
/// (see [`ExecutionPolicy::pin_threads`]), and keeps that pool's other workers spinning between
/// layers (see [`ExecutionPolicy::spin_between_layers`]). A board that also runs the autopilot
/// link can give the network a pool of its own, e.g. two of four cores ([`crate::pinned_thread_pool`]
/// binds its workers the same way; a `rayon::ThreadPoolBuilder` pool leaves them free):
///
/// ```no_run
/// # fn demo(net: &mut lifebuoy_core::DarknetNetwork) -> Result<(), Box<dyn std::error::Error>> {
/// use std::sync::Arc;
/// use lifebuoy_core::ExecutionPolicy;
/// let pool = lifebuoy_core::pinned_thread_pool(2)?;
/// net.set_execution(ExecutionPolicy {
///     thread_pool: Some(Arc::new(pool)),
///     ..ExecutionPolicy::default()
/// });
/// # Ok(()) }
/// ```
#[derive(Debug, Clone)]
pub struct ExecutionPolicy {
    /// The pool a pass runs on; `None`: the crate's pinned pool where
    /// [`Self::pin_threads`] says so (CPU backend, `forward` called from outside any rayon
    /// pool), else the caller's pool (rayon's global one, or the pool of the rayon job that
    /// calls `forward`).
    pub thread_pool: Option<Arc<rayon::ThreadPool>>,
    /// With no [`Self::thread_pool`], whether a pass on the CPU backend runs on the crate's
    /// pool of workers bound each to its own CPUs ([`crate::pinned_thread_pool`], built at the first
    /// such pass) instead of rayon's global pool, whose workers the scheduler may leave two to
    /// a CPU. On the 2-core Zen 4 VM, with 20 ms between passes (a camera's frame period),
    /// yolo-fastest-1.1's whole passes took 0.90-0.93 of the time they took on the global pool
    /// (alternating processes), yolov4-tiny's the same time; the figures behind it are in the
    /// README. A pass called from inside a rayon pool stays on that pool. Turn it off where
    /// other busy threads share these CPUs and the workers should be free to move away from
    /// them (a bound worker waits for its own CPUs).
    pub pin_threads: bool,
    /// Whether the pool's other workers spin (running any pending rayon work, yielding the CPU
    /// between looks) between the layers of a pass instead of going to sleep. It saves the two
    /// futex calls and context switch that wake a sleeping worker for each layer's kernel, at
    /// the price of keeping every thread of the pool busy until the pass returns, even in its
    /// single-threaded stretches (a thread that wants the core gets it at the next yield).
    /// Only the CPU (flex) backend spins; GPU backends never do. The README gives measured
    /// figures for both settings.
    pub spin_between_layers: bool,
}

impl Default for ExecutionPolicy {
    fn default() -> Self {
        Self {
            thread_pool: None,
            pin_threads: true,
            spin_between_layers: true,
        }
    }
}

impl DarknetNetwork {
    /// Builds the network's conv blocks, in darknet order, from `source`.
    pub fn build(spec: NetworkSpec, source: &mut impl ConvSource) -> Result<Self, WeightsError> {
        let convs = build_convs(&spec, source)?;
        Ok(Self {
            convs,
            plan: Plan::new(spec),
            buffers: Arc::default(),
            execution: ExecutionPolicy::default(),
        })
    }

    /// A network with small random weights (for shape checks and benchmarks).
    pub fn init_random(spec: NetworkSpec, device: &Device) -> Self {
        match Self::build(spec, &mut RandomInit::new(device)) {
            Ok(net) => net,
            Err(e) => unreachable!("random initialisation cannot fail: {e}"),
        }
    }

    /// Loads weights from a stream of `len` bytes. The length is checked against the cfg
    /// before anything is read; each layer is folded and moved to the device as it is read,
    /// so loading needs the model plus one layer of extra memory.
    pub fn load<R: Read>(
        spec: NetworkSpec,
        reader: R,
        len: u64,
        device: &Device,
    ) -> Result<(Self, WeightsHeader), WeightsError> {
        let (convs, header) = {
            let mut source = DarknetWeights::new(&spec, reader, len, device)?;
            (build_convs(&spec, &mut source)?, source.finish()?)
        };
        Ok((
            Self {
                convs,
                plan: Plan::new(spec),
                buffers: Arc::default(),
                execution: ExecutionPolicy::default(),
            },
            header,
        ))
    }

    /// Loads a cfg file and a weights file.
    pub fn from_files(
        cfg: impl AsRef<Path>,
        weights: impl AsRef<Path>,
        options: &ParseConfig,
        device: &Device,
    ) -> Result<Self, Error> {
        let (cfg, weights) = (cfg.as_ref(), weights.as_ref());
        let text = std::fs::read(cfg).map_err(|source| Error::Io {
            path: cfg.into(),
            source,
        })?;
        let spec = NetworkSpec::from_cfg_with(&text, options).map_err(|source| Error::Cfg {
            path: Some(cfg.into()),
            source,
        })?;
        let file = File::open(weights).map_err(|source| Error::Io {
            path: weights.into(),
            source,
        })?;
        let len = file
            .metadata()
            .map_err(|source| Error::Io {
                path: weights.into(),
                source,
            })?
            .len();
        let (net, _) = Self::load(spec, BufReader::with_capacity(1 << 20, file), len, device)
            .map_err(|source| Error::Weights {
                path: Some(weights.into()),
                source,
            })?;
        Ok(net)
    }

    /// Sets the arithmetic of the CPU convolutions (see [`Precision`]) and returns the one in
    /// effect: [`Precision::Bf16`] when AMX or AVX-512 BF16 is available, else
    /// [`Precision::F32`].
    ///
    /// In bf16 the first convolution (raw pixels in) stays f32, as do depthwise and grouped
    /// ones, those to fewer than [`crate::nn::conv::BF16_MIN_OUT_CHANNELS`] channels and those
    /// of fewer than [`crate::nn::conv::BF16_MIN_DEPTH`] products per output (where bf16 is
    /// slower). With the first convolution in bf16 too, the worst darknet box of the
    /// shared models fell to IoU 0.64; the convolutions feeding the `[yolo]` layers run in
    /// bf16 since 2026-12-24, which left every box at IoU >= 0.988, and with the shallow
    /// convolutions in f32 every box at IoU >= 0.991 but two that NMS kept over a near tie
    /// (their rival boxes within 0.01 in f32, kept in bf16 instead; see the README's accuracy
    /// table).
    ///
    /// A bf16 convolution whose output only layers that take bf16 maps read (bf16
    /// convolutions, routes, shortcuts, max pools, upsampling by a scale of 1) writes it as a
    /// bf16 map (see [`Precision::Bf16`]); any other layer gets such a map widened to f32
    /// (exactly), and the heads and extra outputs of a pass are always f32.
    ///
    /// The bf16 weights are a copy taken now: after replacing the weights (e.g. loading a
    /// record), call this again, or the convolutions keep using the old copy.
    pub fn set_precision(&mut self, precision: Precision) -> Precision {
        let mut effective = Precision::F32;
        for layer in &self.plan.spec.layers {
            let Some(index) = self.plan.conv_index[layer.index] else {
                continue;
            };
            let kept = if layer.index == 0 {
                Precision::F32
            } else {
                precision
            };
            if self.convs[index].set_precision(kept) == Precision::Bf16 {
                effective = Precision::Bf16;
            }
        }
        let convs = &self.convs;
        let conv_index = &self.plan.conv_index;
        let bf16_conv = |layer: usize| {
            conv_index
                .get(layer)
                .copied()
                .flatten()
                .is_some_and(|c| convs[c].precision() == Precision::Bf16)
        };
        self.plan.bf16_out = self.plan.bf16_outputs(bf16_conv);
        effective
    }

    /// Sets which threads run a forward pass and whether they spin between layers (see
    /// [`ExecutionPolicy`]).
    pub fn set_execution(&mut self, execution: ExecutionPolicy) {
        self.execution = execution;
    }

    /// The execution policy in effect.
    pub fn execution(&self) -> &ExecutionPolicy {
        &self.execution
    }

    /// [`Precision::Bf16`] when any convolution runs in bf16, else [`Precision::F32`].
    pub fn precision(&self) -> Precision {
        if self.convs.iter().any(|c| c.precision() == Precision::Bf16) {
            Precision::Bf16
        } else {
            Precision::F32
        }
    }

    /// The network description.
    pub fn spec(&self) -> &NetworkSpec {
        &self.plan.spec
    }

    /// Darknet indices of the `[yolo]` layers, in order.
    pub fn yolo_layers(&self) -> &[usize] {
        &self.plan.head_sources
    }

    /// Checks that `input` is `[batch, channels, height, width]` of the cfg.
    pub fn check_input(&self, dims: [usize; 4]) -> Result<(), InputError> {
        Ok(self.plan.spec.net.check_input(dims)?)
    }

    /// Runs the network. `[batch, channels, height, width]` → one raw head per `[yolo]` layer,
    /// `[batch, anchors * (5 + classes), h_i, w_i]` (the output of the layer feeding it, before
    /// any sigmoid).
    pub fn forward(&self, input: Tensor<4>) -> Result<Vec<Tensor<4>>, InputError> {
        self.run(input, &[], None)
    }

    /// Runs the network and returns the outputs of the `extra` layers after the heads
    /// (debugging aid: compare any layer with another implementation).
    pub fn forward_with(
        &self,
        input: Tensor<4>,
        extra: &[usize],
    ) -> Result<Vec<Tensor<4>>, InputError> {
        self.run(input, extra, None)
    }

    /// Runs the network and measures each layer's wall time (meaningful on CPU backends,
    /// which execute eagerly; GPU backends queue work asynchronously). The pass runs as
    /// [`Self::forward`] runs it (on the policy's pool, spinning between layers if it says so),
    /// so the times add up to a normal pass's.
    pub fn forward_timed(
        &self,
        input: Tensor<4>,
    ) -> Result<(Vec<Tensor<4>>, Vec<std::time::Duration>), InputError> {
        let mut times = Vec::with_capacity(self.plan.spec.layers.len());
        let heads = self.run(input, &[], Some(&mut times))?;
        Ok((heads, times))
    }

    /// `f` on the policy's thread pool, else (on the CPU backend, called from outside rayon)
    /// on the crate's pinned pool if the policy pins, else on the caller's.
    fn on_pool<R: Send>(&self, cpu: bool, f: impl FnOnce() -> R + Send) -> R {
        if let Some(pool) = &self.execution.thread_pool {
            return pool.install(f);
        }
        if cpu
            && self.execution.pin_threads
            && rayon::current_thread_index().is_none()
            && let Some(pool) = crate::affinity::default_pool()
        {
            return pool.install(f);
        }
        f()
    }

    /// A pass as [`Self::run_inner`] runs it, on one of the pool's workers with the others
    /// spinning (per the policy); `times`, when given, receives each layer's wall time.
    fn run(
        &self,
        input: Tensor<4>,
        extra: &[usize],
        times: Option<&mut Vec<std::time::Duration>>,
    ) -> Result<Vec<Tensor<4>>, InputError> {
        // The whole pass runs on one of rayon's worker threads: every parallel kernel inside
        // is then started from within the pool, instead of injecting a job from the caller's
        // thread and blocking it on a latch once per layer (two cross-thread wake-ups per
        // layer, which dominated small networks).
        // Large buffers freed by the layers are reused through the network's pool.
        let cpu = crate::nn::is_cpu_tensor(&input);
        let spin = self.execution.spin_between_layers && cpu;
        self.on_pool(cpu, || {
            let done = AtomicBool::new(false);
            let done = &done;
            rayon::scope(|scope| {
                if spin {
                    for _ in 1..rayon::current_num_threads() {
                        scope.spawn(move |_| keep_warm(done));
                    }
                }
                // Set even if the pass panics, or the scope would wait for the helpers forever.
                let _finish = SetOnDrop(done);
                self.buffers.install(|| self.run_inner(input, extra, times))
            })
        })
    }

    fn run_inner(
        &self,
        input: Tensor<4>,
        extra: &[usize],
        mut times: Option<&mut Vec<std::time::Duration>>,
    ) -> Result<Vec<Tensor<4>>, InputError> {
        self.check_input(input.dims())?;
        let plan = &self.plan;
        let n = plan.spec.layers.len();
        let keep_extra = |i: usize| extra.contains(&i);
        let mut outputs: Vec<Option<Tensor<4>>> = vec![None; n];
        let mut previous = input;
        for layer in &plan.spec.layers {
            let started = std::time::Instant::now();
            let i = layer.index;
            let take = |outputs: &mut Vec<Option<Tensor<4>>>, j: usize| -> Tensor<4> {
                match &outputs[j] {
                    Some(t) => t.clone(),
                    None => unreachable!("layer {j} output dropped before layer {i}"),
                }
            };
            let out = match &layer.kind {
                LayerKind::Conv(_) => {
                    let index = plan.conv_index[i].unwrap_or_else(|| unreachable!());
                    self.convs[index].forward_map(previous, plan.bf16_out[i])
                }
                LayerKind::Route(r) => {
                    let inputs = r.layers.iter().map(|&j| take(&mut outputs, j)).collect();
                    recycle(previous);
                    route(inputs, r.groups, r.group_id)
                }
                LayerKind::Shortcut(s) => {
                    let others: Vec<Tensor<4>> =
                        s.from.iter().map(|&j| take(&mut outputs, j)).collect();
                    shortcut(previous, others, s.activation)
                }
                LayerKind::MaxPool(m) => {
                    darknet_max_pool(previous, m.size, [m.stride_y, m.stride_x], m.padding)
                }
                LayerKind::AvgPool => global_avg_pool(previous),
                LayerKind::Upsample(u) if u.reverse => downsample_sum(previous, u.stride, u.scale),
                LayerKind::Upsample(u) => upsample_nearest(previous, u.stride, u.scale),
                LayerKind::ScaleChannels(s) => {
                    let (x, scales) = (widened(take(&mut outputs, s.from)), widened(previous));
                    activate(x * scales, s.activation)
                }
                LayerKind::Activation(a) => activate(previous, *a),
                LayerKind::Dropout | LayerKind::Yolo(_) => previous,
            };
            // Drop outputs whose last reader was this layer.
            for (j, slot) in outputs.iter_mut().enumerate().take(i) {
                if plan.last_use[j] == i
                    && !keep_extra(j)
                    && let Some(t) = slot.take()
                {
                    recycle(t);
                }
            }
            if plan.last_use[i] > i || keep_extra(i) {
                outputs[i] = Some(out.clone());
            }
            previous = out;
            if let Some(times) = times.as_deref_mut() {
                times.push(started.elapsed());
            }
        }
        drop(previous);
        let mut result: Vec<Tensor<4>> = plan
            .head_sources
            .iter()
            .map(|&h| widened(outputs[h].clone().unwrap_or_else(|| unreachable!())))
            .collect();
        for &e in extra {
            if let Some(Some(t)) = outputs.get(e) {
                result.push(widened(t.clone()));
            }
        }
        Ok(result)
    }
}

/// Runs pending pool work until `done`, spinning in between instead of sleeping.
///
/// Between two layers the other workers find no work; rayon lets an idle worker sleep after a
/// few rounds, and waking it for the next layer's kernel costs two futex calls and a context
/// switch, which was about 15% of a small network's time. During a pass the other workers
/// therefore run this: they pick up each kernel's jobs as soon as they are queued (like
/// OpenMP's active wait). A helper is spawned first in the pass's scope, so any other worker
/// steals it before the pass's own jobs, and it never waits on the pass; it returns when the
/// pass sets `done`. Between its looks for work it yields the CPU (`sched_yield`, a few hundred
/// nanoseconds when nothing else is runnable there) rather than busy-waiting: when the
/// scheduler has put it on the same core as the pass's own thread (on the Zen 3 VM, after
/// another process's threads had run on both cores), a busy-waiting helper took that core's
/// time slices from the pass, which then ran slower than on one thread (yolo-fastest-1.1 at
/// 320 right after an OpenVINO pass: 11.5-14.0 ms against 6.8-10.8 yielding; alone 6.8-7.8
/// against 7.3-10.2, the VM's noise; back to back, no gap, the same within it).
fn keep_warm(done: &AtomicBool) {
    while !done.load(Ordering::Acquire) {
        if rayon::yield_now() != Some(rayon::Yield::Executed) {
            std::thread::yield_now();
        }
    }
}

/// Sets the flag when dropped.
struct SetOnDrop<'a>(&'a AtomicBool);

impl Drop for SetOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::darknet::random::uniform_f32;

    /// Every layer kind that takes buffers from the pool, on maps large enough to be pooled.
    const CFG: &str = "[net]\nwidth=128\nheight=128\nchannels=3\n\
        [convolutional]\nfilters=32\nsize=3\nstride=1\npad=1\nactivation=mish\n\
        [convolutional]\nfilters=32\nsize=1\nstride=1\npad=1\nactivation=linear\n\
        [shortcut]\nfrom=-2\nactivation=leaky\n\
        [route]\nlayers=-1,-3\n\
        [route]\nlayers=-1\ngroups=2\ngroup_id=1\n\
        [maxpool]\nsize=2\nstride=2\n\
        [convolutional]\nbatch_normalize=1\nfilters=32\nsize=3\nstride=1\npad=1\nactivation=leaky\n\
        [upsample]\nstride=2\n\
        [route]\nlayers=-1,-5\n\
        [convolutional]\nfilters=18\nsize=1\nstride=1\npad=1\nactivation=linear\n\
        [yolo]\nmask=0,1,2\nanchors=10,13,16,30,33,23\nclasses=1\nnum=3\n";

    fn heads(net: &DarknetNetwork, seed: u64) -> Vec<Vec<f32>> {
        let device = crate::cpu_device();
        let x = Tensor::<4>::from_data(
            TensorData::new(uniform_f32(seed, 3 * 128 * 128), [1, 3, 128, 128]),
            &device,
        );
        let heads = net.forward(x).unwrap_or_else(|e| panic!("{e}"));
        heads
            .into_iter()
            .map(|h| h.into_data().try_to_vec::<f32>().unwrap_or_default())
            .collect()
    }

    #[test]
    fn reused_buffers_do_not_change_the_heads() {
        let spec = NetworkSpec::from_cfg(CFG).unwrap_or_else(|e| panic!("{e}"));
        let device = crate::cpu_device();
        let net = DarknetNetwork::init_random(spec, &device);
        let first = heads(&net, 1);
        let after_first = net.buffers.held();
        assert!(
            after_first.0 > 0,
            "the pass should leave its large buffers in the pool"
        );
        // Another frame, then the first again: buffers now hold stale values of other frames.
        let other = heads(&net, 2);
        assert_ne!(other, first);
        assert_eq!(heads(&net, 1), first);
        // From the third frame on, frames take from the pool what they give back: it does not
        // grow. (The first frame leaves fewer: the pass takes some before it gives any back;
        // and each frame's input, in a buffer of the caller's that no map of this cfg fits, is
        // held until the pass after next frees it. With this cfg, 3 buffers after the first
        // frame, 6 after every later one.)
        let steady = net.buffers.held();
        assert!(
            steady.0 <= after_first.0 + 3,
            "{after_first:?} -> {steady:?}"
        );
        for seed in 3..8 {
            heads(&net, seed);
            let (count, bytes) = net.buffers.held();
            assert!(count <= steady.0 && bytes <= steady.1);
        }
        // And a fresh network (empty pool) gives the same numbers.
        let fresh = DarknetNetwork {
            convs: net.convs.clone(),
            plan: net.plan.clone(),
            buffers: Arc::default(),
            execution: ExecutionPolicy::default(),
        };
        assert_eq!(heads(&fresh, 1), first);
    }

    #[test]
    fn bf16_precision_is_an_opt_in_that_can_be_undone() {
        let spec = NetworkSpec::from_cfg(CFG).unwrap_or_else(|e| panic!("{e}"));
        let mut net = DarknetNetwork::init_random(spec, &crate::cpu_device());
        assert_eq!(net.precision(), Precision::F32);
        let exact = heads(&net, 1);
        let effective = net.set_precision(Precision::Bf16);
        assert_eq!(effective, net.precision());
        assert_eq!(effective == Precision::Bf16, Precision::Bf16.is_available());
        // The first conv (raw pixels) and the head conv (18 filters, under BF16_MIN_OUT_CHANNELS)
        // stay f32; the two in between run in bf16.
        let bf16_convs = net
            .convs
            .iter()
            .filter(|c| c.precision() == Precision::Bf16)
            .count();
        assert_eq!(bf16_convs, if effective == Precision::Bf16 { 2 } else { 0 });
        let reduced = heads(&net, 1);
        let worst = lifebuoy_test_support::max_rel_diff(&reduced[0], &exact[0]);
        // Two bf16 layers: inputs and weights rounded to 8 bits of mantissa (2^-9 relative
        // each), sums of up to 288 products in f32.
        assert!(worst < 2e-2, "bf16 heads differ from f32 by {worst}");
        if effective == Precision::Bf16 {
            assert!(worst > 0.0, "bf16 must change the arithmetic");
        }
        assert_eq!(net.set_precision(Precision::F32), Precision::F32);
        assert_eq!(heads(&net, 1), exact);
    }

    /// In bf16, maps that only bf16 layers read stay bf16 between them: through 1x1 and 3x3
    /// convs, a shortcut, a concatenating route, a route of one group, an upsample and a max
    /// pool; the head conv gets f32. The heads stay f32, close to the f32 network's and to
    /// bf16 without maps (whose arithmetic differs only in the rounding of the shortcut's
    /// addends and sum).
    #[test]
    fn bf16_maps_flow_between_bf16_layers() {
        const MAPS: &str = "[net]\nwidth=64\nheight=64\nchannels=3\n\
            [convolutional]\nfilters=32\nsize=3\nstride=1\npad=1\nactivation=mish\n\
            [convolutional]\nfilters=32\nsize=1\nstride=1\npad=1\nactivation=mish\n\
            [convolutional]\nfilters=32\nsize=3\nstride=1\npad=1\nactivation=mish\n\
            [shortcut]\nfrom=-2\nactivation=linear\n\
            [convolutional]\nfilters=32\nsize=3\nstride=2\npad=1\nactivation=leaky\n\
            [upsample]\nstride=2\n\
            [route]\nlayers=-1,-3\n\
            [route]\nlayers=-1\ngroups=2\ngroup_id=1\n\
            [convolutional]\nfilters=32\nsize=1\nstride=1\npad=1\nactivation=leaky\n\
            [maxpool]\nsize=2\nstride=2\n\
            [convolutional]\nfilters=32\nsize=3\nstride=1\npad=1\nactivation=leaky\n\
            [convolutional]\nfilters=18\nsize=1\nstride=1\npad=1\nactivation=linear\n\
            [yolo]\nmask=0,1,2\nanchors=10,13,16,30,33,23\nclasses=1\nnum=3\n";
        let spec = NetworkSpec::from_cfg(MAPS).unwrap_or_else(|e| panic!("{e}"));
        let device = crate::cpu_device();
        let mut net = DarknetNetwork::init_random(spec, &device);
        let run = |net: &DarknetNetwork| {
            let x = Tensor::<4>::from_data(
                TensorData::new(uniform_f32(4, 3 * 64 * 64), [1, 3, 64, 64]),
                &device,
            );
            let heads = net.forward(x).unwrap_or_else(|e| panic!("{e}"));
            assert!(heads.iter().all(|h| h.dtype() == burn::tensor::DType::F32));
            heads
                .into_iter()
                .flat_map(|h| h.into_data().try_to_vec::<f32>().unwrap_or_default())
                .collect::<Vec<f32>>()
        };
        let exact = run(&net);
        if net.set_precision(Precision::Bf16) != Precision::Bf16 {
            assert!(net.plan.bf16_out.iter().all(|&b| !b));
            return;
        }
        // Convs 1, 2 (read by the shortcut too), 4 (read by the upsample) and 8 (by the max
        // pool): those whose readers all take bf16 maps (conv 10 feeds the f32 head conv).
        let maps: Vec<usize> = (0..net.plan.bf16_out.len())
            .filter(|&i| net.plan.bf16_out[i])
            .collect();
        assert_eq!(maps, vec![1, 2, 4, 8]);
        let with_maps = run(&net);
        net.plan.bf16_out.fill(false);
        let without = run(&net);
        let worst = lifebuoy_test_support::max_rel_diff;
        // Six bf16 layers: inputs and weights rounded to 8 bits of mantissa (2^-9 relative
        // each), sums of up to 288 products in f32; the maps add one rounding of the shortcut.
        assert!(
            worst(&with_maps, &exact) < 3e-2,
            "{}",
            worst(&with_maps, &exact)
        );
        let between = worst(&with_maps, &without);
        assert!(
            between > 0.0 && between < 2e-2,
            "maps against none: {between}"
        );
    }

    #[test]
    fn passes_run_from_inside_rayon_jobs_and_side_by_side() {
        use rayon::prelude::*;
        // Each pass spawns helpers that spin until it is done; passes nested in rayon jobs (a
        // user's parallel batch) must neither deadlock nor change the numbers.
        let spec = NetworkSpec::from_cfg(CFG).unwrap_or_else(|e| panic!("{e}"));
        let net = DarknetNetwork::init_random(spec, &crate::cpu_device());
        let expected: Vec<_> = (0..6).map(|seed| heads(&net, seed)).collect();
        let nested: Vec<_> = (0..6)
            .into_par_iter()
            .map(|seed| heads(&net, seed))
            .collect();
        assert_eq!(nested, expected);
        let threads: Vec<_> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..3)
                .map(|seed| {
                    let net = &net;
                    scope.spawn(move || heads(net, seed))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|_| panic!("pass panicked")))
                .collect()
        });
        assert_eq!(threads, expected[..3]);
    }

    #[test]
    fn a_pass_runs_on_the_policys_own_pool_with_or_without_spinning() {
        let spec = NetworkSpec::from_cfg(CFG).unwrap_or_else(|e| panic!("{e}"));
        let mut net = DarknetNetwork::init_random(spec, &crate::cpu_device());
        let expected = heads(&net, 4);
        assert!(net.execution().spin_between_layers && net.execution().thread_pool.is_none());
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap_or_else(|e| panic!("{e}"));
            let pool = Arc::new(pool);
            for spin_between_layers in [true, false] {
                net.set_execution(ExecutionPolicy {
                    thread_pool: Some(pool.clone()),
                    spin_between_layers,
                    ..ExecutionPolicy::default()
                });
                assert_eq!(
                    heads(&net, 4),
                    expected,
                    "{threads} threads, spin {spin_between_layers}"
                );
            }
        }
    }
}

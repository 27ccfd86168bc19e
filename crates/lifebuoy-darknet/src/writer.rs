//! Emits darknet cfg text layer by layer, tracking layer indices so that routes and shortcuts
//! can name earlier layers; references are written relative (`-k`), as darknet cfgs usually are.

use std::fmt::Write;

use crate::{Activation, ConvSpec};

/// A cfg being written.
#[derive(Debug, Clone)]
pub struct CfgWriter {
    text: String,
    layers: usize,
}

impl CfgWriter {
    /// Starts a cfg with the given `[net]` section body (`key=value` lines).
    pub fn new(net_section: &str) -> Self {
        Self {
            text: format!("[net]\n{}\n", net_section.trim_end()),
            layers: 0,
        }
    }

    /// Index of the last layer written (the next layer's input).
    ///
    /// Writing must have started with at least one layer; before that this returns 0.
    pub fn last(&self) -> usize {
        self.layers.saturating_sub(1)
    }

    fn push(&mut self, section: &str, body: String) -> usize {
        let _ = write!(self.text, "\n[{section}]\n{body}");
        self.layers += 1;
        self.layers - 1
    }

    fn relative(&self, layer: usize) -> i64 {
        layer as i64 - self.layers as i64
    }

    /// Adds a comment line.
    pub fn comment(&mut self, text: &str) {
        let _ = write!(self.text, "\n# {text}\n");
    }

    /// `[convolutional]`.
    pub fn conv(&mut self, c: &ConvSpec) -> usize {
        let mut body = String::new();
        if c.batch_normalize {
            body.push_str("batch_normalize=1\n");
        }
        let _ = writeln!(body, "filters={}\nsize={}", c.filters, c.size);
        if c.stride_x == c.stride_y {
            let _ = writeln!(body, "stride={}", c.stride_x);
        } else {
            let _ = writeln!(body, "stride_x={}\nstride_y={}", c.stride_x, c.stride_y);
        }
        if c.padding == c.size / 2 {
            body.push_str("pad=1\n");
        } else {
            let _ = writeln!(body, "padding={}", c.padding);
        }
        if c.groups != 1 {
            let _ = writeln!(body, "groups={}", c.groups);
        }
        let _ = writeln!(body, "activation={}", c.activation.darknet_name());
        self.push("convolutional", body)
    }

    /// `[route]` of the given absolute layer indices.
    pub fn route(&mut self, layers: &[usize]) -> usize {
        let refs: Vec<String> = layers
            .iter()
            .map(|&l| self.relative(l).to_string())
            .collect();
        self.push("route", format!("layers = {}\n", refs.join(",")))
    }

    /// `[shortcut]` adding `from` to the previous layer, linear.
    pub fn shortcut(&mut self, from: usize) -> usize {
        let body = format!(
            "from={}\nactivation={}\n",
            self.relative(from),
            Activation::Linear.darknet_name()
        );
        self.push("shortcut", body)
    }

    /// `[maxpool]` with darknet's default (same-size) padding.
    pub fn maxpool(&mut self, size: usize, stride: usize) -> usize {
        self.push("maxpool", format!("stride={stride}\nsize={size}\n"))
    }

    /// `[upsample]`.
    pub fn upsample(&mut self, stride: usize) -> usize {
        self.push("upsample", format!("stride={stride}\n"))
    }

    /// `[yolo]` with a ready-made body.
    pub fn yolo(&mut self, body: String) -> usize {
        self.push("yolo", body)
    }

    /// The cfg text.
    pub fn finish(self) -> String {
        self.text
    }
}

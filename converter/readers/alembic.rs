//! Alembic (`.abc`, Ogawa container): animated PolyMesh `P` samples, `.faceIndices` /
//! `.faceCounts` (polygons fan-triangulated; Alembic winding is clockwise, ours is
//! counter-clockwise), the time sampling (uniform, cyclic, acyclic), parent Xforms applied.
//!
//! Written from the format as the Alembic library lays it out (lib/Alembic/Ogawa and
//! AbcCoreOgawa; read for understanding, nothing copied):
//! - Ogawa: `Ogawa` magic, a frozen byte (0xff once the writer closed the file), a u16
//!   version and the u64 offset of the root group. A group is a u64 child count and that
//!   many u64 child words; a word with the top bit set is a data node (u64 size + bytes),
//!   else a group; offset 0 means empty.
//! - Archive (root group): [0] file version, [1] library version, [2] the top object,
//!   [3] archive metadata, [4] time samplings, [5] indexed metadata.
//! - Object group: [0] its property compound, [1..=n] child objects, last: child headers
//!   (name, metadata) followed by 32 bytes of hashes.
//! - Compound property group: one child per property, last: the property headers.
//! - Array property group: per stored sample a data node (16-byte key + values) and a
//!   dimensions node; scalar properties store one data node per sample. Repeated samples
//!   are not stored again: the header's first/last changed indices map sample indices to
//!   stored ones.

use super::bytes::ByteReader;
use crate::ir::{AnimatedMesh, SourceInfo};
use crate::ConvertError;
use glam::{DMat4, DQuat, DVec3};
use std::path::Path;

pub const MAGIC: &[u8] = b"Ogawa";
const HDF5_MAGIC: &[u8] = b"\x89HDF\r\n\x1a\n";
const DATA_BIT: u64 = 1 << 63;
/// Object nesting beyond this is refused: Ogawa offsets can point back up the file, and a
/// crafted file must not recurse forever.
const MAX_DEPTH: usize = 256;

struct Ogawa<'a> {
    bytes: &'a [u8],
    path: &'a Path,
}

impl<'a> Ogawa<'a> {
    fn malformed(&self, offset: u64, expected: impl Into<String>, found: impl Into<String>) -> ConvertError {
        ConvertError::Malformed {
            path: self.path.to_path_buf(),
            offset,
            expected: expected.into(),
            found: found.into(),
        }
    }

    fn u64_at(&self, offset: u64, what: &str) -> Result<u64, ConvertError> {
        let o = offset as usize;
        match self.bytes.get(o..o.saturating_add(8)) {
            Some(s) if o.checked_add(8).is_some() => Ok(u64::from_le_bytes(s.try_into().unwrap())),
            _ => Err(self.malformed(
                offset,
                format!("8 bytes of {what}"),
                format!("a file of {} bytes", self.bytes.len()),
            )),
        }
    }

    /// The child words of the group at `word` (an empty group for offset 0).
    fn group(&self, word: u64, what: &str) -> Result<Vec<u64>, ConvertError> {
        if word & DATA_BIT != 0 {
            return Err(self.malformed(word & !DATA_BIT, format!("a group for {what}"), "a data node"));
        }
        if word == 0 {
            return Ok(Vec::new());
        }
        let count = self.u64_at(word, &format!("the child count of {what}"))?;
        let room = (self.bytes.len() as u64).saturating_sub(word + 8) / 8;
        if count > room {
            return Err(self.malformed(word, format!("at most {room} children in {what}"), format!("a count of {count}")));
        }
        (0..count).map(|i| self.u64_at(word + 8 + 8 * i, what)).collect()
    }

    /// The bytes of the data node at `word` (empty for offset 0).
    fn data(&self, word: u64, what: &str) -> Result<&'a [u8], ConvertError> {
        if word & DATA_BIT == 0 {
            return Err(self.malformed(word, format!("a data node for {what}"), "a group"));
        }
        let offset = word & !DATA_BIT;
        if offset == 0 {
            return Ok(&[]);
        }
        let size = self.u64_at(offset, &format!("the size of {what}"))?;
        let start = offset + 8;
        let room = (self.bytes.len() as u64).saturating_sub(start);
        if size > room {
            return Err(self.malformed(offset, format!("at most {room} bytes of {what}"), format!("a size of {size}")));
        }
        Ok(&self.bytes[start as usize..(start + size) as usize])
    }
}

fn child(words: &[u64], i: usize, ogawa: &Ogawa, at: u64, what: &str) -> Result<u64, ConvertError> {
    words
        .get(i)
        .copied()
        .ok_or_else(|| ogawa.malformed(at, format!("child {i} ({what})"), format!("{} children", words.len())))
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum PropKind {
    Compound,
    Scalar,
    Array,
}

#[derive(Clone, Debug)]
struct PropHeader {
    name: String,
    kind: PropKind,
    pod: u8,
    extent: u8,
    samples: u32,
    first_changed: u32,
    last_changed: u32,
    time_sampling: u32,
}

impl PropHeader {
    /// Stored sample for sample index `i` (repeats are not stored again).
    fn stored_index(&self, i: u32) -> usize {
        if i < self.first_changed || self.last_changed < self.first_changed || (self.first_changed == 0 && self.last_changed == 0) {
            0
        } else if i >= self.last_changed {
            (self.last_changed - self.first_changed + 1) as usize
        } else {
            (i - self.first_changed + 1) as usize
        }
    }
}

// Alembic's plain-old-data type codes.
const POD_BOOL: u8 = 0;
const POD_U8: u8 = 1;
const POD_I32: u8 = 6;
const POD_F32: u8 = 10;
const POD_F64: u8 = 11;

fn metadata_map(text: &str) -> Vec<(String, String)> {
    text.split(';')
        .filter_map(|kv| kv.split_once('='))
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

fn schema_of(metadata: &str) -> Option<String> {
    metadata_map(metadata).into_iter().find(|(k, _)| k == "schema").map(|(_, v)| v)
}

struct Archive<'a> {
    ogawa: Ogawa<'a>,
    /// Objects still allowed: a crafted file can point many children at one group, so the
    /// walk is bounded by what the file could honestly hold.
    object_budget: std::cell::Cell<usize>,
    /// Per time sampling: (time per cycle, sample times of one cycle).
    time_samplings: Vec<(f64, Vec<f64>)>,
    indexed_metadata: Vec<String>,
}

/// A compound property: its headers and the group words of its children.
struct Compound {
    headers: Vec<PropHeader>,
    children: Vec<u64>,
}

struct Object {
    path: String,
    schema: Option<String>,
    properties: Option<Compound>,
    children: Vec<Object>,
}

fn take_hinted(r: &mut ByteReader, hint: u32, what: &str) -> Result<u32, ConvertError> {
    Ok(match hint {
        0 => r.take(1, what)?[0] as u32,
        1 => u16::from_le_bytes(r.take(2, what)?.try_into().unwrap()) as u32,
        2 => u32::from_le_bytes(r.take(4, what)?.try_into().unwrap()),
        _ => return Err(r.malformed(r.pos, format!("a size hint of 0-2 for {what}"), format!("{hint}"))),
    })
}

impl<'a> Archive<'a> {
    fn open(bytes: &'a [u8], path: &'a Path) -> Result<(Archive<'a>, u64), ConvertError> {
        let ogawa = Ogawa { bytes, path };
        if bytes.starts_with(HDF5_MAGIC) {
            return Err(ConvertError::Unsupported {
                path: path.to_path_buf(),
                message: "HDF5-backed Alembic archives are not read; re-export as Ogawa (e.g. `abcconvert -toOgawa in.abc out.abc`)".into(),
            });
        }
        if bytes.len() < 16 || !bytes.starts_with(MAGIC) {
            return Err(ogawa.malformed(0, "the Ogawa magic and a 16-byte header", format!("{} bytes", bytes.len().min(16))));
        }
        if bytes[5] != 0xff {
            return Err(ogawa.malformed(
                5,
                "the frozen byte 0xff (a cleanly closed file)",
                format!("{:#04x}: the writer did not finish", bytes[5]),
            ));
        }
        let root = ogawa.u64_at(8, "the root group offset")?;
        let top = ogawa.group(root, "the archive root")?;
        if top.len() < 6 {
            return Err(ogawa.malformed(
                root,
                "6 archive children (versions, top object, metadata, time samplings)",
                format!("{}", top.len()),
            ));
        }
        let version = ogawa.data(top[0], "the file version")?;
        if version.len() != 4 || i32::from_le_bytes(version.try_into().unwrap()) < 0 {
            return Err(ogawa.malformed(
                top[0] & !DATA_BIT,
                "a 4-byte Alembic Ogawa file version",
                format!("{} bytes", version.len()),
            ));
        }
        let mut archive = Archive {
            object_budget: std::cell::Cell::new(bytes.len() / 16 + 1),
            time_samplings: Vec::new(),
            indexed_metadata: vec![String::new()],
            ogawa,
        };
        archive.read_time_samplings(top[4])?;
        archive.read_indexed_metadata(top[5])?;
        Ok((archive, top[2]))
    }

    fn read_time_samplings(&mut self, word: u64) -> Result<(), ConvertError> {
        let bytes = self.ogawa.data(word, "the time samplings")?;
        let mut r = ByteReader::new(bytes, self.ogawa.path);
        while r.pos < bytes.len() {
            let _max_sample = r.take(4, "a time sampling's sample count")?;
            let tpc = f64::from_le_bytes(r.take(8, "a time per cycle")?.try_into().unwrap());
            let n = u32::from_le_bytes(r.take(4, "a time sampling's time count")?.try_into().unwrap()) as usize;
            if n > (bytes.len() - r.pos) / 8 {
                return Err(r.malformed(r.pos, format!("{n} sample times"), "the end of the time samplings"));
            }
            let times = (0..n)
                .map(|_| f64::from_le_bytes(r.take(8, "a sample time").unwrap().try_into().unwrap()))
                .collect();
            self.time_samplings.push((tpc, times));
        }
        Ok(())
    }

    fn read_indexed_metadata(&mut self, word: u64) -> Result<(), ConvertError> {
        let bytes = self.ogawa.data(word, "the indexed metadata")?;
        let mut r = ByteReader::new(bytes, self.ogawa.path);
        while r.pos < bytes.len() {
            let n = r.take(1, "a metadata length")?[0] as usize;
            let s = r.take(n, "a metadata string")?;
            self.indexed_metadata.push(String::from_utf8_lossy(s).into_owned());
        }
        Ok(())
    }

    fn metadata(&self, index: u32, at: u64) -> Result<String, ConvertError> {
        self.indexed_metadata.get(index as usize).cloned().ok_or_else(|| {
            self.ogawa.malformed(
                at,
                format!("a metadata index below {}", self.indexed_metadata.len()),
                format!("{index}"),
            )
        })
    }

    /// Time of sample `i` under time sampling `ts`.
    fn sample_time(&self, ts: u32, i: usize) -> f64 {
        let (tpc, times) = match self.time_samplings.get(ts as usize) {
            Some(t) if !t.1.is_empty() => t,
            _ => return i as f64,
        };
        // Acyclic samplings store every time and use this sentinel as their time per cycle.
        let acyclic = *tpc >= f64::MAX / 32.0 * 0.999;
        if acyclic {
            times.get(i).copied().unwrap_or(f64::NAN)
        } else {
            let n = times.len();
            times[i % n] + (i / n) as f64 * tpc
        }
    }

    fn compound(&self, word: u64) -> Result<Compound, ConvertError> {
        let children = self.ogawa.group(word, "a compound property")?;
        let mut headers = Vec::new();
        if let Some(&last) = children.last() {
            if last & DATA_BIT != 0 {
                headers = self.property_headers(last)?;
            }
        }
        if headers.len() > children.len().saturating_sub(1) {
            return Err(self.ogawa.malformed(
                word,
                format!("at most {} property headers", children.len().saturating_sub(1)),
                format!("{}", headers.len()),
            ));
        }
        Ok(Compound { headers, children })
    }

    fn property_headers(&self, word: u64) -> Result<Vec<PropHeader>, ConvertError> {
        let bytes = self.ogawa.data(word, "property headers")?;
        let at = word & !DATA_BIT;
        let mut r = ByteReader::new(bytes, self.ogawa.path);
        let mut out = Vec::new();
        while r.pos < bytes.len() {
            let info = u32::from_le_bytes(r.take(4, "a property info word")?.try_into().unwrap());
            let kind = match info & 3 {
                0 => PropKind::Compound,
                1 => PropKind::Scalar,
                _ => PropKind::Array,
            };
            let hint = (info & 0xc) >> 2;
            let mut h = PropHeader {
                name: String::new(),
                kind,
                pod: 0,
                extent: 0,
                samples: 0,
                first_changed: 0,
                last_changed: 0,
                time_sampling: 0,
            };
            if kind != PropKind::Compound {
                h.pod = ((info & 0xf0) >> 4) as u8;
                if h.pod > 13 {
                    return Err(self
                        .ogawa
                        .malformed(at + r.pos as u64, "a POD type code 0-13", format!("{}", h.pod)));
                }
                h.extent = ((info & 0xff000) >> 12) as u8;
                h.samples = take_hinted(&mut r, hint, "a sample count")?;
                if info & 0x200 != 0 {
                    h.first_changed = take_hinted(&mut r, hint, "a first changed index")?;
                    h.last_changed = take_hinted(&mut r, hint, "a last changed index")?;
                    if h.first_changed > h.last_changed || (h.samples > 0 && h.last_changed >= h.samples) {
                        return Err(self.ogawa.malformed(
                            at + r.pos as u64,
                            format!("changed indices within {} samples", h.samples),
                            format!("{}..{}", h.first_changed, h.last_changed),
                        ));
                    }
                } else if info & 0x800 != 0 {
                    h.first_changed = 0;
                    h.last_changed = 0;
                } else {
                    h.first_changed = 1;
                    h.last_changed = h.samples.saturating_sub(1);
                }
                if info & 0x100 != 0 {
                    h.time_sampling = take_hinted(&mut r, hint, "a time sampling index")?;
                }
            }
            let name_len = take_hinted(&mut r, hint, "a property name length")? as usize;
            h.name = String::from_utf8_lossy(r.take(name_len, "a property name")?).into_owned();
            if (info & 0xff00000) >> 20 == 0xff {
                let n = take_hinted(&mut r, hint, "a metadata length")? as usize;
                r.take(n, "inline property metadata")?;
            }
            out.push(h);
        }
        Ok(out)
    }

    /// The object hierarchy below the group at `word`.
    fn object(&self, word: u64, path: String, schema: Option<String>, depth: usize) -> Result<Object, ConvertError> {
        if depth > MAX_DEPTH {
            return Err(self
                .ogawa
                .malformed(word, format!("objects nested at most {MAX_DEPTH} deep"), "deeper nesting"));
        }
        match self.object_budget.get().checked_sub(1) {
            Some(left) => self.object_budget.set(left),
            None => {
                return Err(self
                    .ogawa
                    .malformed(word, "each object stored once", "more objects than the file can hold"))
            }
        }
        let children = self.ogawa.group(word, "an object")?;
        let mut obj = Object {
            path,
            schema,
            properties: None,
            children: Vec::new(),
        };
        if let Some(&first) = children.first() {
            if first & DATA_BIT == 0 {
                obj.properties = Some(self.compound(first)?);
            }
        }
        let Some(&last) = children.last() else {
            return Ok(obj);
        };
        if last & DATA_BIT == 0 {
            return Ok(obj);
        }
        let bytes = self.ogawa.data(last, "object headers")?;
        if bytes.len() <= 32 {
            return Ok(obj);
        }
        let at = last & !DATA_BIT;
        let mut r = ByteReader::new(&bytes[..bytes.len() - 32], self.ogawa.path);
        let mut index = 0;
        while r.pos < r.bytes.len() {
            let n = u32::from_le_bytes(r.take(4, "an object name length")?.try_into().unwrap()) as usize;
            let name = String::from_utf8_lossy(r.take(n, "an object name")?).into_owned();
            let md_index = r.take(1, "a metadata index")?[0];
            let metadata = if md_index == 0xff {
                let m = u32::from_le_bytes(r.take(4, "a metadata length")?.try_into().unwrap()) as usize;
                String::from_utf8_lossy(r.take(m, "object metadata")?).into_owned()
            } else {
                self.metadata(md_index as u32, at)?
            };
            index += 1;
            let word = child(&children, index, &self.ogawa, at, "a child object")?;
            let child_path = if obj.path == "/" {
                format!("/{name}")
            } else {
                format!("{}/{name}", obj.path)
            };
            obj.children.push(self.object(word, child_path, schema_of(&metadata), depth + 1)?);
        }
        Ok(obj)
    }

    /// A property's stored samples, with its group read once (a property is read sample
    /// by sample, hundreds of times for P).
    fn samples<'c>(&self, c: &'c Compound, prop: usize) -> Result<Samples<'c>, ConvertError> {
        let header = &c.headers[prop];
        let what = format!("a sample of property {}", header.name);
        Ok(Samples {
            header,
            group: self.ogawa.group(c.children[prop], &what)?,
            at: c.children[prop],
            what,
        })
    }

    /// Raw values (key stripped) of sample `i`.
    fn sample(&self, s: &Samples, i: u32) -> Result<&'a [u8], ConvertError> {
        let stored = s.header.stored_index(i);
        let slot = if s.header.kind == PropKind::Array { 2 * stored } else { stored };
        let word = child(&s.group, slot, &self.ogawa, s.at, &s.what)?;
        let data = self.ogawa.data(word, &s.what)?;
        if data.is_empty() {
            return Ok(data);
        }
        if data.len() < 16 {
            return Err(self
                .ogawa
                .malformed(word & !DATA_BIT, "a 16-byte sample key", format!("{} bytes", data.len())));
        }
        Ok(&data[16..])
    }

    /// One sample of a property read only once.
    fn sample_bytes(&self, c: &Compound, prop: usize, i: u32) -> Result<&'a [u8], ConvertError> {
        self.sample(&self.samples(c, prop)?, i)
    }
}

/// A property's header and the child words of its group.
struct Samples<'c> {
    header: &'c PropHeader,
    group: Vec<u64>,
    at: u64,
    what: String,
}

impl Compound {
    fn find(&self, name: &str) -> Option<usize> {
        self.headers.iter().position(|h| h.name == name)
    }
}

fn f32s(bytes: &[u8]) -> Vec<f32> {
    bytes.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()
}

fn i32s(bytes: &[u8]) -> Vec<i32> {
    bytes.chunks_exact(4).map(|c| i32::from_le_bytes(c.try_into().unwrap())).collect()
}

fn f64s(bytes: &[u8]) -> Vec<f64> {
    bytes.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect()
}

/// An Xform's local matrix per sample and whether it inherits its parent's.
struct Xform {
    samples: Vec<DMat4>,
    time_sampling: u32,
    inherits: bool,
}

/// One op of an Alembic xform stack as a column-vector matrix. The op code is the high
/// nibble of each `.ops` byte; values are consumed in stack order.
fn xform_op(op: u8, vals: &mut std::slice::Iter<f64>) -> Option<DMat4> {
    let mut next = |n: usize| -> Option<Vec<f64>> { (0..n).map(|_| vals.next().copied()).collect() };
    Some(match op >> 4 {
        0 => {
            let v = next(3)?;
            DMat4::from_scale(DVec3::new(v[0], v[1], v[2]))
        }
        1 => {
            let v = next(3)?;
            DMat4::from_translation(DVec3::new(v[0], v[1], v[2]))
        }
        2 => {
            let v = next(4)?;
            let axis = DVec3::new(v[0], v[1], v[2]).normalize_or_zero();
            if axis == DVec3::ZERO {
                DMat4::IDENTITY
            } else {
                DMat4::from_quat(DQuat::from_axis_angle(axis, v[3].to_radians()))
            }
        }
        // Alembic matrices are row-vector (translation in the last row): the same 16
        // numbers read column by column are the column-vector matrix.
        3 => DMat4::from_cols_array(&next(16)?.try_into().ok()?),
        4 => DMat4::from_rotation_x(next(1)?[0].to_radians()),
        5 => DMat4::from_rotation_y(next(1)?[0].to_radians()),
        6 => DMat4::from_rotation_z(next(1)?[0].to_radians()),
        _ => return None,
    })
}

fn read_xform(a: &Archive, obj: &Object) -> Result<Xform, ConvertError> {
    let identity = Xform {
        samples: vec![DMat4::IDENTITY],
        time_sampling: 0,
        inherits: true,
    };
    let Some(props) = &obj.properties else { return Ok(identity) };
    let Some(xi) = props.find(".xform") else { return Ok(identity) };
    if props.headers[xi].kind != PropKind::Compound {
        return Ok(identity);
    }
    let x = a.compound(props.children[xi])?;
    let bad = |what: String| ConvertError::invalid(a.ogawa.path, format!("Xform {}: {what}", obj.path));
    let ops: Vec<u8> = match x.find(".ops") {
        Some(i) if x.headers[i].pod == POD_U8 => a.sample_bytes(&x, i, 0)?.to_vec(),
        Some(_) => return Err(bad(".ops is not uint8".into())),
        None => Vec::new(),
    };
    let inherits = match x.find(".inherits") {
        Some(i) if x.headers[i].pod == POD_BOOL => {
            let h = &x.headers[i];
            // Inheritance can be animated in principle; the first sample decides here.
            h.samples == 0 || a.sample_bytes(&x, i, 0)?.first().is_none_or(|b| *b != 0)
        }
        _ => true,
    };
    let Some(vi) = x.find(".vals") else {
        return Ok(Xform { inherits, ..identity });
    };
    let vh = &x.headers[vi];
    if vh.pod != POD_F64 {
        return Err(bad(format!(".vals has POD type {}, expected float64", vh.pod)));
    }
    let stored = a.samples(&x, vi)?;
    let mut samples = Vec::new();
    for s in 0..vh.samples.max(1) {
        let vals = f64s(a.sample(&stored, s)?);
        let mut it = vals.iter();
        let mut m = DMat4::IDENTITY;
        for &op in &ops {
            let op_m = xform_op(op, &mut it).ok_or_else(|| bad(format!("op {op:#04x} has too few values or an unknown code")))?;
            // The first op is outermost: M = op0 · op1 · ... (a point meets the last op first).
            m *= op_m;
        }
        samples.push(m);
    }
    Ok(Xform {
        samples,
        time_sampling: vh.time_sampling,
        inherits,
    })
}

impl Xform {
    /// The sample in effect at time `t` (the last one at or before it).
    fn at(&self, a: &Archive, t: f64) -> DMat4 {
        if self.samples.len() == 1 {
            return self.samples[0];
        }
        let mut best = 0;
        for i in 0..self.samples.len() {
            if a.sample_time(self.time_sampling, i) <= t + 1e-9 {
                best = i;
            }
        }
        self.samples[best]
    }
}

fn collect_meshes<'o>(obj: &'o Object, chain: &mut Vec<&'o Object>, out: &mut Vec<(Vec<&'o Object>, &'o Object)>) {
    for c in &obj.children {
        if c.schema.as_deref().is_some_and(|s| s.starts_with("AbcGeom_PolyMesh")) {
            out.push((chain.clone(), c));
        }
        chain.push(c);
        collect_meshes(c, chain, out);
        chain.pop();
    }
}

/// Reads an animated PolyMesh: the one at `abc_path`, else the first one whose points
/// change over time (else the first PolyMesh).
pub fn read_alembic(path: &Path, fps: Option<f64>, abc_path: Option<&str>) -> Result<AnimatedMesh, ConvertError> {
    let bytes = std::fs::read(path).map_err(|e| ConvertError::io(path, e))?;
    parse_alembic(&bytes, path, fps, abc_path)
}

struct MeshProps {
    geom: Compound,
    p: usize,
    indices: usize,
    counts: usize,
}

fn mesh_props(a: &Archive, mesh: &Object) -> Result<MeshProps, ConvertError> {
    let missing = |what: &str| ConvertError::invalid(a.ogawa.path, format!("PolyMesh {}: no {what}", mesh.path));
    let props = mesh.properties.as_ref().ok_or_else(|| missing("properties"))?;
    let gi = props.find(".geom").ok_or_else(|| missing(".geom compound"))?;
    let geom = a.compound(props.children[gi])?;
    let p = geom.find("P").ok_or_else(|| missing("P (points)"))?;
    let indices = geom.find(".faceIndices").ok_or_else(|| missing(".faceIndices"))?;
    let counts = geom.find(".faceCounts").ok_or_else(|| missing(".faceCounts"))?;
    for (i, pod, extent, name) in [
        (p, POD_F32, 3, "P"),
        (indices, POD_I32, 1, ".faceIndices"),
        (counts, POD_I32, 1, ".faceCounts"),
    ] {
        let h = &geom.headers[i];
        if h.kind != PropKind::Array || h.pod != pod || h.extent != extent {
            return Err(ConvertError::Unsupported {
                path: a.ogawa.path.to_path_buf(),
                message: format!(
                    "PolyMesh {}: {name} is {:?} of POD {} x{}, expected an array of {} x{extent}",
                    mesh.path,
                    h.kind,
                    h.pod,
                    h.extent,
                    if pod == POD_F32 { "float32" } else { "int32" }
                ),
            });
        }
    }
    Ok(MeshProps { geom, p, indices, counts })
}

/// The file's sample of a topology property; every stored sample must equal the first.
fn constant_ints(a: &Archive, m: &MeshProps, prop: usize, mesh: &Object) -> Result<Vec<i32>, ConvertError> {
    let h = &m.geom.headers[prop];
    let stored = a.samples(&m.geom, prop)?;
    let first = a.sample(&stored, 0)?;
    if h.first_changed != 0 || h.last_changed != 0 {
        for s in h.first_changed..=h.last_changed {
            if a.sample(&stored, s)? != first {
                return Err(ConvertError::Unsupported {
                    path: a.ogawa.path.to_path_buf(),
                    message: format!("PolyMesh {}: {} changes at sample {s} (varying topology)", mesh.path, h.name),
                });
            }
        }
    }
    Ok(i32s(first))
}

pub fn parse_alembic(bytes: &[u8], path: &Path, fps: Option<f64>, abc_path: Option<&str>) -> Result<AnimatedMesh, ConvertError> {
    let (a, top) = Archive::open(bytes, path)?;
    let root = a.object(top, "/".into(), None, 0)?;
    let mut meshes = Vec::new();
    collect_meshes(&root, &mut Vec::new(), &mut meshes);
    let list = || meshes.iter().map(|(_, m)| m.path.clone()).collect::<Vec<_>>().join(", ");
    let chosen = match abc_path {
        Some(want) => meshes.iter().find(|(_, m)| m.path == want).ok_or_else(|| {
            ConvertError::invalid(
                path,
                format!(
                    "no PolyMesh at {want}; the file has: {}",
                    if meshes.is_empty() { "none".into() } else { list() }
                ),
            )
        })?,
        None => {
            let mut animated = None;
            for entry in &meshes {
                let props = mesh_props(&a, entry.1)?;
                if props.geom.headers[props.p].samples > 1 {
                    animated = Some(entry);
                    break;
                }
            }
            animated
                .or(meshes.first())
                .ok_or_else(|| ConvertError::invalid(path, "holds no PolyMesh"))?
        }
    };
    let (chain, mesh) = (&chosen.0, chosen.1);
    let m = mesh_props(&a, mesh)?;
    let ph = m.geom.headers[m.p].clone();
    let t_count = ph.samples as usize;
    if t_count == 0 {
        return Err(ConvertError::invalid(path, format!("PolyMesh {} has no point samples", mesh.path)));
    }

    // Topology: fan-triangulate each polygon, reversed to counter-clockwise.
    let counts = constant_ints(&a, &m, m.counts, mesh)?;
    let indices = constant_ints(&a, &m, m.indices, mesh)?;
    let points = a.samples(&m.geom, m.p)?;
    let first_points = a.sample(&points, 0)?;
    let n = first_points.len() / 12;
    let mut triangles = Vec::new();
    let mut at = 0usize;
    for (f, &c) in counts.iter().enumerate() {
        if c < 0 || at + c as usize > indices.len() {
            return Err(ConvertError::invalid(
                path,
                format!(
                    "PolyMesh {}: face {f} has {c} corners, past the {} face indices",
                    mesh.path,
                    indices.len()
                ),
            ));
        }
        let poly = &indices[at..at + c as usize];
        at += c as usize;
        if let Some(&bad) = poly.iter().find(|&&i| i < 0 || i as usize >= n) {
            return Err(ConvertError::invalid(
                path,
                format!("PolyMesh {}: face {f} uses point {bad}, but there are {n}", mesh.path),
            ));
        }
        for k in 1..poly.len().saturating_sub(1) {
            triangles.push([poly[0] as u32, poly[k + 1] as u32, poly[k] as u32]);
        }
    }

    let xforms: Vec<Xform> = chain
        .iter()
        .filter(|o| o.schema.as_deref().is_some_and(|s| s.starts_with("AbcGeom_Xform")))
        .map(|o| read_xform(&a, o))
        .collect::<Result<_, _>>()?;
    let times: Vec<f64> = (0..t_count).map(|i| a.sample_time(ph.time_sampling, i)).collect();
    let mut frames = Vec::with_capacity(t_count * n);
    for (t, &time) in times.iter().enumerate() {
        let p = f32s(a.sample(&points, t as u32)?);
        if p.len() != 3 * n {
            return Err(ConvertError::Unsupported {
                path: path.to_path_buf(),
                message: format!(
                    "PolyMesh {}: sample {t} has {} points, sample 0 has {n} (varying topology)",
                    mesh.path,
                    p.len() / 3
                ),
            });
        }
        // World matrix: parents outermost; an Xform that does not inherit cuts the chain.
        let mut world = DMat4::IDENTITY;
        for x in xforms.iter().rev() {
            world = x.at(&a, time) * world;
            if !x.inherits {
                break;
            }
        }
        if world == DMat4::IDENTITY {
            frames.extend(p.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        } else {
            frames.extend(p.chunks_exact(3).map(|c| {
                let v = world.transform_point3(DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64));
                [v.x as f32, v.y as f32, v.z as f32]
            }));
        }
    }

    let mut warnings = Vec::new();
    let file_fps = if t_count > 1 {
        let steps: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
        let mean = (times[t_count - 1] - times[0]) / (t_count - 1) as f64;
        if steps.iter().any(|s| (s - mean).abs() > 1e-6 * mean.abs().max(1e-9)) {
            warnings.push(format!(
                "sample times are not evenly spaced; frames are taken as evenly spaced at their mean rate {:.4} fps",
                1.0 / mean
            ));
        }
        // Times are stored as seconds, so 1/10 s steps give 9.999999999999998 fps; snap
        // rates within 1e-6 of an integer to it.
        (mean > 0.0).then(|| {
            let f = 1.0 / mean;
            if (f - f.round()).abs() < 1e-6 {
                f.round()
            } else {
                f
            }
        })
    } else {
        None
    };
    if times[0].abs() > 1e-9 {
        warnings.push(format!("the first sample is at t = {:.6} s; frame 0 is that sample", times[0]));
    }
    let name = mesh.path.rsplit('/').next().map(str::to_string);
    Ok(AnimatedMesh {
        frames,
        triangles,
        vertices: n,
        fps: fps.or(file_fps).unwrap_or(super::DEFAULT_FPS),
        source: SourceInfo {
            path: path.to_path_buf(),
            format: "alembic".into(),
            name,
            up_axis: None,
            files: vec![path.to_path_buf()],
            warnings,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ConvertError;

    fn sample() -> Vec<u8> {
        std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/golden/riggedsimple_abc/riggedsimple.abc")).unwrap()
    }

    fn parse(bytes: &[u8]) -> Result<AnimatedMesh, ConvertError> {
        parse_alembic(bytes, Path::new("t.abc"), None, None)
    }

    #[test]
    fn reads_the_bundled_file() {
        let m = parse(&sample()).unwrap();
        assert_eq!((m.vertices, m.frame_count(), m.triangles.len()), (160, 62, 188));
        assert_eq!(m.fps, 30.0);
        assert_eq!(m.source.name.as_deref(), Some("riggedsimpleShape"));
    }

    #[test]
    fn rejects_wrong_magic() {
        let mut b = sample();
        b[0] = b'X';
        assert!(matches!(parse(&b), Err(ConvertError::Malformed { offset: 0, .. })));
    }

    #[test]
    fn rejects_a_file_the_writer_did_not_close() {
        let mut b = sample();
        b[5] = 0;
        assert!(matches!(parse(&b), Err(ConvertError::Malformed { offset: 5, .. })));
    }

    #[test]
    fn names_hdf5_archives() {
        let mut b = HDF5_MAGIC.to_vec();
        b.extend_from_slice(&[0; 64]);
        match parse(&b) {
            Err(ConvertError::Unsupported { message, .. }) => assert!(message.contains("HDF5"), "{message}"),
            other => panic!("expected Unsupported, got {:?}", other.map(|m| m.vertices)),
        }
    }

    #[test]
    fn rejects_a_root_offset_past_the_end() {
        let mut b = sample();
        let past = b.len() as u64 + 100;
        b[8..16].copy_from_slice(&past.to_le_bytes());
        assert!(matches!(parse(&b), Err(ConvertError::Malformed { .. })));
    }

    #[test]
    fn every_truncation_is_an_error_not_a_panic() {
        let b = sample();
        let mut cuts: Vec<usize> = (0..b.len()).step_by(509).collect();
        cuts.extend(b.len() - 64..b.len());
        for cut in cuts {
            assert!(parse(&b[..cut]).is_err(), "a file cut at {cut} of {} bytes parsed", b.len());
        }
    }

    #[test]
    fn corrupted_bytes_never_panic() {
        let b = sample();
        // A fixed pseudo-random walk over positions, so the test is the same every run.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..3000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let mut c = b.clone();
            let at = (state % c.len() as u64) as usize;
            c[at] ^= (state >> 32) as u8 | 1;
            let _ = parse(&c);
        }
    }

    #[test]
    fn picks_a_mesh_by_path_and_lists_them_when_missing() {
        let b = sample();
        let m = parse_alembic(&b, Path::new("t.abc"), None, Some("/riggedsimple/riggedsimpleShape")).unwrap();
        assert_eq!(m.vertices, 160);
        match parse_alembic(&b, Path::new("t.abc"), None, Some("/nope")) {
            Err(ConvertError::Invalid { message, .. }) => assert!(message.contains("/riggedsimple/riggedsimpleShape"), "{message}"),
            other => panic!("expected Invalid, got {:?}", other.map(|m| m.vertices)),
        }
    }

    #[test]
    fn xform_ops_compose_outermost_first() {
        // translate(1,0,0) then rotateZ(90): a point on +X turns to +Y, then moves by +X.
        let vals = [1.0, 0.0, 0.0, 90.0];
        let mut it = vals.iter();
        let t = xform_op(0x10, &mut it).unwrap();
        let r = xform_op(0x60, &mut it).unwrap();
        let p = (t * r).transform_point3(DVec3::X);
        assert!((p - DVec3::new(1.0, 1.0, 0.0)).length() < 1e-12, "{p}");
    }
}

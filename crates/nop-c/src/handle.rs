//! Handles: a C caller holds a 64-bit id, never a pointer into Rust. Each
//! kind of object has its table; an id names its kind, its slot and the
//! slot's generation, so that a handle is looked up before use and a zero,
//! freed or other kind's handle is `NOP_STATUS_INVALID_HANDLE`, not a read
//! of freed memory. A freed slot is reused with the next generation (24
//! bits): a stale copy of a handle is refused until its slot has been reused
//! 16 777 215 times.
//!
//! A lookup takes the table's read lock and clones the object's `Arc` (no
//! allocation); `free` takes the write lock and drops the table's `Arc`, so
//! a call in flight on another thread keeps its object until it returns.

use std::sync::{Arc, RwLock};

use crate::status::{Checked, Failure};

const INDEX_BITS: u32 = 32;
const GENERATION_BITS: u32 = 24;
const GENERATION_MASK: u64 = (1 << GENERATION_BITS) - 1;

struct Slot<T> {
    generation: u32,
    value: Option<Arc<T>>,
}

struct Slots<T> {
    entries: Vec<Slot<T>>,
    free: Vec<u32>,
}

/// The live objects of one kind.
pub(crate) struct Table<T> {
    kind: u8,
    what: &'static str,
    slots: RwLock<Slots<T>>,
}

impl<T> Table<T> {
    /// An empty table for the objects `what` ("compensator"), tagged `kind` (1..=255).
    pub(crate) const fn new(kind: u8, what: &'static str) -> Self {
        Table { kind, what, slots: RwLock::new(Slots { entries: Vec::new(), free: Vec::new() }) }
    }

    fn id(&self, index: u32, generation: u32) -> u64 {
        (u64::from(self.kind) << (INDEX_BITS + GENERATION_BITS)) | (u64::from(generation) << INDEX_BITS) | (u64::from(index) + 1)
    }

    /// A new live object; its handle's id.
    pub(crate) fn insert(&self, value: T) -> u64 {
        let mut slots = self.slots.write().unwrap_or_else(|p| p.into_inner());
        let value = Some(Arc::new(value));
        let index = match slots.free.pop() {
            Some(i) => {
                let slot = &mut slots.entries[i as usize];
                slot.value = value;
                i
            }
            None => {
                slots.entries.push(Slot { generation: 1, value });
                (slots.entries.len() - 1) as u32
            }
        };
        let generation = slots.entries[index as usize].generation;
        self.id(index, generation)
    }

    /// The slot of `id`, or why it names no live object of this kind.
    fn locate(&self, id: u64, slots: &Slots<T>) -> Checked<usize> {
        let what = self.what;
        if id == 0 {
            return Err(Failure::Handle(format!("a zero {what} handle (never filled by a successful constructor)")));
        }
        let kind = (id >> (INDEX_BITS + GENERATION_BITS)) as u8;
        if kind != self.kind {
            return Err(Failure::Handle(format!("{id:#018x} is not a {what} handle")));
        }
        let generation = ((id >> INDEX_BITS) & GENERATION_MASK) as u32;
        let index = (id & u64::from(u32::MAX)).wrapping_sub(1) as usize;
        match slots.entries.get(index) {
            Some(slot) if slot.generation == generation && slot.value.is_some() => Ok(index),
            _ => Err(Failure::Handle(format!("{what} handle {id:#018x} was freed (or never made here)"))),
        }
    }

    /// The object `id` names.
    pub(crate) fn get(&self, id: u64) -> Checked<Arc<T>> {
        let slots = self.slots.read().unwrap_or_else(|p| p.into_inner());
        let index = self.locate(id, &slots)?;
        Ok(Arc::clone(slots.entries[index].value.as_ref().expect("located slots are live")))
    }

    /// Free the object `id` names (once: a second free is an invalid handle).
    pub(crate) fn remove(&self, id: u64) -> Checked<()> {
        let value = {
            let mut slots = self.slots.write().unwrap_or_else(|p| p.into_inner());
            let index = self.locate(id, &slots)?;
            let slot = &mut slots.entries[index];
            slot.generation = if u64::from(slot.generation) == GENERATION_MASK { 1 } else { slot.generation + 1 };
            let value = slot.value.take();
            slots.free.push(index as u32);
            value
        };
        // Dropped outside the lock (a compensator's drop can take a while).
        drop(value);
        Ok(())
    }
}

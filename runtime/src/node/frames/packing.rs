//! A frame type's packed form: the [`Packing`] codecs and the packed frame's header.

use std::sync::Arc;

use super::{Message, Refused};
use crate::wire;

/// A frame type's compact binary form, beside its JSON one: a codec that keeps what repeats
/// from frame to frame (a robot's layout of sensors and effectors), so that packing and
/// unpacking a frame is mostly copying numbers. A publisher holds one codec and a subscriber
/// another; each sees every frame of its stream in order (a subscriber: every one it gets).
///
/// On the wire a packed frame is [`PACKED_MAGIC`], its `seq` (u64, little-endian), then the
/// body [`pack`](Self::pack) writes.
pub trait Packing<T>: Default + Send + 'static {
    /// Whether the type has a packed form (false only for [`Unpacked`]).
    const PACKED: bool = true;
    /// Appends the body of `value`'s packed form to `out`.
    fn pack(&mut self, value: &T, out: &mut Vec<u8>);
    /// Checks and converts a received body; the error says what is wrong with it.
    fn unpack(&mut self, body: &[u8]) -> Result<T, Refused>;
    /// [`unpack`](Self::unpack) into `into`, a frame this codec unpacked before, reusing its
    /// storage where it can. On error `into` holds a value that must not be used.
    fn unpack_into(&mut self, body: &[u8], into: &mut T) -> Result<(), Refused> {
        *into = self.unpack(body)?;
        Ok(())
    }
}

/// The first bytes of every packed frame.
pub const PACKED_MAGIC: [u8; 4] = *b"cbF1";

/// The [`Packing`] of a type that has no packed form: its frames go as JSON only.
#[derive(Debug, Default)]
pub struct Unpacked;

impl<T> Packing<T> for Unpacked {
    const PACKED: bool = false;
    fn pack(&mut self, _: &T, _: &mut Vec<u8>) {}
    fn unpack(&mut self, _: &[u8]) -> Result<T, Refused> {
        Err(Refused::new("this stream has no packed form"))
    }
}

/// A packed frame's `seq` and body, or why the bytes are not a packed frame.
fn split_packed(bytes: &[u8]) -> Result<(u64, &[u8]), Refused> {
    if bytes.len() > wire::MAX_PAYLOAD {
        return Err(Refused::new(format!(
            "a packed frame is at most {} bytes, this one is {}",
            wire::MAX_PAYLOAD,
            bytes.len()
        )));
    }
    let Some((magic, rest)) = bytes.split_first_chunk::<4>() else {
        return Err(Refused::new("a packed frame is too short for its header"));
    };
    if *magic != PACKED_MAGIC {
        return Err(Refused::new(format!(
            "a packed frame begins with {PACKED_MAGIC:?}, this one with {magic:?}"
        )));
    }
    let Some((seq, body)) = rest.split_first_chunk::<8>() else {
        return Err(Refused::new("a packed frame is too short for its header"));
    };
    Ok((u64::from_le_bytes(*seq), body))
}

/// Writes `frame`'s packed form to `out`: the header ([`PACKED_MAGIC`], `seq`), then the body
/// `codec` packs.
pub fn pack_frame<T: Message>(seq: u64, frame: &T, codec: &mut T::Packing, out: &mut Vec<u8>) {
    out.extend_from_slice(&PACKED_MAGIC);
    out.extend_from_slice(&seq.to_le_bytes());
    codec.pack(frame, out);
}

/// A packed frame's `seq` and value, checked and unpacked by `codec`; the error says what is
/// wrong with the bytes.
pub fn unpack_frame<T: Message>(bytes: &[u8], codec: &mut T::Packing) -> Result<(u64, T), Refused> {
    let (seq, body) = split_packed(bytes)?;
    Ok((seq, codec.unpack(body)?))
}

/// [`unpack_frame`] into `into`, a frame `codec` unpacked before (reusing its storage where
/// the codec can); on error `into` holds a value that must not be used.
pub fn unpack_frame_into<T: Message>(
    bytes: &[u8],
    codec: &mut T::Packing,
    into: &mut T,
) -> Result<u64, Refused> {
    let (seq, body) = split_packed(bytes)?;
    codec.unpack_into(body, into)?;
    Ok(seq)
}

/// A node's decoder of one stream from elsewhere: its codec, and the frame the next one is
/// unpacked into.
pub(super) struct Decoder<T: Message> {
    codec: T::Packing,
    /// The frame before the latest: once no reader holds it any more, the next frame is
    /// unpacked into it in place (for a robot's frames, only numbers copied).
    spare: Option<Arc<T>>,
}

impl<T: Message> Default for Decoder<T> {
    fn default() -> Self {
        Self {
            codec: T::Packing::default(),
            spare: None,
        }
    }
}

impl<T: Message> Decoder<T> {
    /// A sample's packed frame unpacked and checked, with its `seq`.
    pub(super) fn unpack(
        &mut self,
        sample: &zenoh::sample::Sample,
    ) -> Result<(u64, Arc<T>), Refused> {
        let bytes = sample.payload().to_bytes();
        if let Some(mut spare) = self.spare.take()
            && let Some(frame) = Arc::get_mut(&mut spare)
        {
            // On error the spare is dropped: what it holds is not a frame.
            let seq = unpack_frame_into::<T>(&bytes, &mut self.codec, frame)?;
            return Ok((seq, spare));
        }
        let (seq, frame) = unpack_frame::<T>(&bytes, &mut self.codec)?;
        Ok((seq, Arc::new(frame)))
    }

    /// Keeps the frame the latest replaced, to unpack a later one into.
    pub(super) fn recycle(&mut self, replaced: Option<Arc<T>>) {
        self.spare = replaced;
    }
}

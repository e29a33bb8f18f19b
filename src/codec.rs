//! Serde adapters that store numeric arrays as one MessagePack `bin` of little-endian bytes.
//!
//! rmp-serde writes a `Vec<f32>` element by element (5 bytes each) and decodes it slowly
//! (about 0.5 GB/s); a single byte string keeps cache reads bound by zstd and blake3 instead.
//! Use as `#[serde(with = "crate::codec::f32s")]` on `Vec<f32>` fields (likewise `f64s`, `u32s`).

macro_rules! le_vec_codec {
    ($name:ident, $t:ty, $n:expr) => {
        #[doc = concat!("`Vec<", stringify!($t), ">` as one little-endian byte string.")]
        pub mod $name {
            use serde::{Deserializer, Serializer};

            /// Serializes the vector as a byte string.
            pub fn serialize<S: Serializer>(v: &[$t], s: S) -> Result<S::Ok, S::Error> {
                let mut bytes = Vec::with_capacity(v.len() * $n);
                for x in v {
                    bytes.extend_from_slice(&x.to_le_bytes());
                }
                s.serialize_bytes(&bytes)
            }

            /// Deserializes a byte string written by [`serialize`], converting straight from
            /// the decoder's (borrowed, when it can) bytes without an intermediate copy.
            pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<$t>, D::Error> {
                struct V;
                impl<'de> serde::de::Visitor<'de> for V {
                    type Value = Vec<$t>;
                    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                        f.write_str("a byte string of little-endian numbers")
                    }
                    fn visit_bytes<E: serde::de::Error>(self, b: &[u8]) -> Result<Self::Value, E> {
                        if b.len() % $n != 0 {
                            return Err(E::custom(concat!(
                                "byte length is not a multiple of ",
                                stringify!($n)
                            )));
                        }
                        Ok(b.chunks_exact($n)
                            .map(|c| <$t>::from_le_bytes(c.try_into().expect("chunk size")))
                            .collect())
                    }
                    fn visit_seq<A: serde::de::SeqAccess<'de>>(
                        self,
                        mut seq: A,
                    ) -> Result<Self::Value, A::Error> {
                        let mut b = Vec::new();
                        while let Some(x) = seq.next_element::<u8>()? {
                            b.push(x);
                        }
                        self.visit_bytes(&b)
                    }
                }
                d.deserialize_bytes(V)
            }
        }
    };
}

le_vec_codec!(f32s, f32, 4);
le_vec_codec!(f64s, f64, 8);
le_vec_codec!(u32s, u32, 4);

#[cfg(test)]
mod tests {
    use serde::{Deserialize, Serialize};

    #[derive(Serialize, Deserialize, PartialEq, Debug)]
    struct S {
        #[serde(with = "super::f32s")]
        a: Vec<f32>,
        #[serde(with = "super::f64s")]
        b: Vec<f64>,
        #[serde(with = "super::u32s")]
        c: Vec<u32>,
    }

    #[test]
    fn roundtrip_is_exact_and_compact() {
        let s = S {
            a: vec![1.5, -0.0, f32::MAX, 1e-30],
            b: vec![std::f64::consts::PI, -2.0],
            c: vec![0, u32::MAX, 7],
        };
        let bytes = rmp_serde::to_vec(&s).unwrap();
        // 3 bin headers (2 bytes each) + payloads + array header: far below 5 bytes per float.
        assert!(
            bytes.len() < 4 * 4 + 2 * 8 + 3 * 4 + 12,
            "{} bytes",
            bytes.len()
        );
        let back: S = rmp_serde::from_slice(&bytes).unwrap();
        assert_eq!(back.a[1].to_bits(), (-0.0f32).to_bits());
        assert_eq!(back, s);
    }
}

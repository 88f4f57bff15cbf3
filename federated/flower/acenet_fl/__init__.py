"""Flower glue for federated ACE-Net: the arrays travel by tensor name; the Rust
`fed-client` binary does all training, evaluation and the reference aggregation."""

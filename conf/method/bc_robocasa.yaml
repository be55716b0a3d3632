# method=bc with RoboCasa's own BC-Transformer training schedule (for a GPU).
# RoboCasa's BC-Transformer schedule (robomimic's bc_transformer template as RoboCasa's config
# generator sets it), for a GPU: clo method=bc_robocasa task=open_drawer split=source
# Where robomimic 0.3.0 lacks RoboCasa's part (ResNet18ConvFiLM, seq_length 10 with
# supervise_all_steps, lr warm-up) the nearest 0.3.0 part is used: ResNet18Conv, frame stack 10,
# a constant lr. The batch size is the robocasa branch's as read from a fork; check it against
# yours. About 53M parameters; a checkpoint with its optimizer state is ~0.6 GB (keep_checkpoints).
defaults:
  - bc
  - _self_

schedule: robocasa
epochs: 500
steps_per_epoch: 500
batch_size: 8
image_size: 128
context_length: 10
backbone: ResNet18Conv
embed_dim: 512
num_layers: 6
num_heads: 8
lr: 1.0e-4
device: cuda
num_data_workers: 4

# LLaMA-Factory LoRA SFT of Qwen2.5-1.5B-Instruct on the dataset `rally export-sft` writes
# (the paper's Algorithm 2, lines 7-11; it fine-tunes Qwen2.5 with LoRA in LLaMA-Factory).
#
#   rally export-sft runs/collect --out data/rally          # data/rally/rally_sft.json + dataset_info.json
#   llamafactory-cli train configs/finetune/qwen2.5-1.5b-lora.yaml
#
# Not a rally config file (rally reads only TOML); the paths below are relative to the directory
# llamafactory-cli runs in. Key names follow LLaMA-Factory's examples/train_lora/*.yaml.

### model
model_name_or_path: Qwen/Qwen2.5-1.5B-Instruct
trust_remote_code: true

### method
stage: sft
do_train: true
finetuning_type: lora
lora_rank: 8
lora_alpha: 16
lora_dropout: 0.05
lora_target: all

### dataset
dataset_dir: data/rally          # where export-sft wrote dataset_info.json
dataset: rally_sft               # the entry export-sft registered (--name)
template: qwen                   # Qwen2.5's chat template: the system turn is X_task + M_CoT
cutoff_len: 2048                 # system + Y(o) is ~600-900 tokens, the answer 200-400
overwrite_cache: true
preprocessing_num_workers: 4

### output
output_dir: saves/qwen2.5-1.5b-rally/lora/sft
logging_steps: 10
save_steps: 500
plot_loss: true
overwrite_output_dir: true

### train
per_device_train_batch_size: 4
gradient_accumulation_steps: 4
learning_rate: 1.0e-4
num_train_epochs: 3.0
lr_scheduler_type: cosine
warmup_ratio: 0.1
bf16: true
ddp_timeout: 180000000

### eval (the paper's loss curve validates from step 500)
val_size: 0.05
per_device_eval_batch_size: 4
eval_strategy: steps
eval_steps: 500

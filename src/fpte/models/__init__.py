"""Learned models: grasp generators (cVAE, diffusion, MDN) and the grasp evaluator.

Every model is conditioned on the BPS of the observed cloud, is chosen by name from one
registry (`make_model`, `available_models`), trains with `train_model` and is saved and loaded
as a self-describing safetensors file (`save_model`, `load_model`).
"""

from fpte.models.base import (
    GraspModel,
    ModelConfig,
    available_models,
    make_model,
    model_class,
    register_model,
)
from fpte.models.cvae import CvaeConfig, CvaeGenerator
from fpte.models.diffusion import DiffusionConfig, DiffusionGenerator
from fpte.models.evaluator import EvaluatorConfig, GraspEvaluator
from fpte.models.generator import GraspGenerator
from fpte.models.hard_negatives import perturb_grasps
from fpte.models.mdn import MdnConfig, MdnGenerator
from fpte.models.metrics import average_precision, classification_report, roc_auc
from fpte.models.pretrained import available_pretrained, load_pretrained, pretrained_path
from fpte.models.quality import SampleQuality, sample_quality
from fpte.models.train import EpochStats, TrainConfig, TrainReport, evaluate, train_model
from fpte.models.training_data import AugmentConfig, TrainingData
from fpte.models.weights import load_model, model_info, save_model

__all__ = [
    "AugmentConfig",
    "CvaeConfig",
    "CvaeGenerator",
    "DiffusionConfig",
    "DiffusionGenerator",
    "EpochStats",
    "EvaluatorConfig",
    "GraspEvaluator",
    "GraspGenerator",
    "GraspModel",
    "MdnConfig",
    "MdnGenerator",
    "ModelConfig",
    "SampleQuality",
    "TrainConfig",
    "TrainReport",
    "TrainingData",
    "available_models",
    "available_pretrained",
    "average_precision",
    "classification_report",
    "evaluate",
    "load_model",
    "load_pretrained",
    "make_model",
    "model_class",
    "model_info",
    "perturb_grasps",
    "pretrained_path",
    "register_model",
    "roc_auc",
    "sample_quality",
    "save_model",
    "train_model",
]

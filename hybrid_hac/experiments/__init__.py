"""The paper's experiments and the model-card generators, as importable modules with
command lines (``python -m hybrid_hac.experiments.<name> --help``).

* :mod:`.model_card`: the low-level model card's figures (flat ground, forces);
* :mod:`.high_level_card`: the stage-two card (compliance fits, conditioned slopes,
  Table II constant force);
* :mod:`.compliance_fit`: the compliance characteristic's fit (paper Fig. 6);
* :mod:`.tracking_ablation`, :mod:`.ablation_seeds`: the velocity-tracking ablation
  (paper Fig. 5) and its seed study;
* :mod:`.force_probe`, :mod:`.force_diagnosis`, :mod:`.flat_diagnosis`: where a
  low level's force head or flat-ground figures lose (diagnoses).

Their scenarios are shipped with :mod:`hybrid_hac.eval` (``hybrid_hac/eval/scenarios``).
Speed and quality benchmarks stay in the repository's ``benchmarks/``.
"""

"""The low level's model card: every figure against its target, and the last line
``model_card force_hrmse=X force_rmse=Y vel_head_rmse=V vx_rmse=T flat_survival=S``.

    python benchmarks/model_card.py --low go1_low_v2 --num-envs 256 \
        --card docs/model_card_go1_low_v2.md

See :mod:`hybrid_hac.experiments.model_card` (this script runs it).
"""

from hybrid_hac.experiments.model_card import main

if __name__ == "__main__":
    main()

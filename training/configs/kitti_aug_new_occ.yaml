# Table 4 "loss on new occ": the aug loss only on pasted objects and the pixels they newly
# occlude (instead of max(non-occluded, object mask)).
base: kitti_final.yaml
name: kitti_aug_new_occ
sem_aug: {loss_on_new_occ_only: true}
